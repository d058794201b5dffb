// `mpirun -n K culm doe|calibrate` (calib/cluster.hpp), over TCP on the loopback interface as
// between the nodes of a cluster: the same results.csv as one process (but the rank, node
// and run_s columns), a killed job that resumes without rerunning finished runs, a deck
// error that every rank exits 2 on with one message, a rank that dies under
// --enable-recovery. Built only where CMake found MPI (CULM_MPIEXEC).
#include <catch2/catch.hpp>

#ifdef CULM_MPIEXEC

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <map>
#include <string>
#include <thread>
#include <vector>

#include "calib/runner.hpp"
#include "test_helpers.hpp"

using namespace culm::test;

namespace {

// mpirun as root needs these; for another user they change nothing
const std::string kEnv = "env OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 ";
// more ranks than cores, no binding to cores (they are shared), TCP on loopback
const std::string kMpirun = kEnv + quote(CULM_MPIEXEC) +
                            " --oversubscribe --bind-to none --mca btl self,tcp --mca btl_tcp_if_include lo"
                            " --mca oob_tcp_if_include lo";

std::string culm_exe() { return quote(CULM_BINARY); }

struct Table {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;
  int column(const std::string& name) const {
    const auto it = std::find(header.begin(), header.end(), name);
    return it == header.end() ? -1 : static_cast<int>(it - header.begin());
  }
};

Table table(const fs::path& csv) {
  const auto ls = lines(slurp(csv));
  Table t;
  if (ls.empty()) return t;
  t.header = cells(ls[0]);
  for (std::size_t k = 1; k < ls.size(); ++k) t.rows.push_back(cells(ls[k]));
  return t;
}

// A results.csv of an MPI job: the columns rank, node, run_s (last) are there and filled
// in for every run that ran; the table without them.
Table without_place(const Table& t, int ranks) {
  REQUIRE(t.header.size() >= 3);
  const std::size_t n = t.header.size();
  CHECK(t.header[n - 3] == "rank");
  CHECK(t.header[n - 2] == "node");
  CHECK(t.header[n - 1] == "run_s");
  Table o;
  o.header.assign(t.header.begin(), t.header.end() - 3);
  for (const auto& r : t.rows) {
    REQUIRE(r.size() == n);
    const int rank = std::stoi(r[n - 3]);
    CHECK(rank >= 0);
    CHECK(rank < ranks);
    CHECK(!r[n - 2].empty());
    CHECK(std::stod(r[n - 1]) > 0);
    o.rows.emplace_back(r.begin(), r.end() - 3);
  }
  return o;
}

void check_same(const Table& a, const Table& b) {
  CHECK(a.header == b.header);
  REQUIRE(a.rows.size() == b.rows.size());
  for (std::size_t k = 0; k < a.rows.size(); ++k) {
    INFO("row " << k + 1);
    CHECK(a.rows[k] == b.rows[k]);  // every cell as text: F_B in its shortest exact form
  }
}

// The number after "key": in the --json line (mpirun may add lines of its own).
double mpi_json_number(const std::string& out, const std::string& key) {
  std::string j;
  for (const auto& l : lines(out))
    if (l.rfind("{\"command\":", 0) == 0) j = l;
  const auto p = j.find("\"" + key + "\":");
  return p == std::string::npos ? -1 : std::strtod(j.c_str() + p + key.size() + 3, nullptr);
}

std::string deck_line(const char* example) {
  return "base = " + quote((fs::path(CULM_SOURCE_DIR) / "examples" / example).string()) + "\n";
}

// Bending settings for runs of a fraction of a second (as the CLI tests use).
const char* kCoarse =
    "[set]\nbending.speed = 0.5\nbending.settle_time = 0.0003\nbending.stroke = 0.0008\n"
    "simulation.dt_fraction = 0.4\noutput.interval = 1.0\n";

// A 2 x 2 full factorial whose runs with max_speed at its low level fail (numerical).
std::string doe_deck() {
  return deck_line("internode.toml") + kCoarse +
         "[design]\nkind = \"full-factorial\"\n"
         "[[factors]]\nsymbol = \"vmax\"\npath = \"simulation.max_speed\"\nlow = 0.05\nhigh = 500\n"
         "[[factors]]\nsymbol = \"BDS\"\npath = \"bonds.internode-internode.disk_scale\"\nlow = 0.9\nhigh = 1.8\n";
}

// PB-8 with three factors and three seeds: 24 runs of about half a second each (longer
// strokes), to be killed midway.
std::string long_doe_deck() {
  return deck_line("internode.toml") +
         "seeds = [1, 2, 3]\n[set]\nbending.speed = 0.5\nbending.settle_time = 0.0003\nbending.stroke = 0.004\n"
         "simulation.dt_fraction = 0.4\noutput.interval = 1.0\n"
         "[design]\nkind = \"plackett-burman\"\nruns = 8\nreplicates = 3\n"
         "[[factors]]\npath = \"bonds.internode-internode.disk_scale\"\nlow = 0.9\nhigh = 1.8\n"
         "[[factors]]\npath = \"bonds.internode-internode.normal_stiffness\"\nlow = 5e10\nhigh = 25e10\n"
         "[[factors]]\npath = \"materials.internode.poisson\"\nlow = 0.15\nhigh = 0.45\n";
}

// Runs a command in its own process group (so that the whole MPI job can be killed at
// once) with its output in files; returns its pid.
pid_t start(const std::string& cmd, const fs::path& out) {
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::setpgid(0, 0);
    const std::string c = cmd + " > " + quote(out.string()) + " 2>&1";
    ::execl("/bin/sh", "sh", "-c", c.c_str(), static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::setpgid(pid, pid);
  return pid;
}

bool zombie(pid_t pid) {
  const std::string stat = slurp("/proc/" + std::to_string(pid) + "/stat");
  const auto close = stat.rfind(')');
  return close != std::string::npos && close + 2 < stat.size() && stat[close + 2] == 'Z';
}

// The same sweep by one process with 2 workers and by mpirun -n 2 (one run at a time
// each): both done.
struct Both {
  CommandResult one, mpi;
};
Both one_and_mpi(const std::string& command, const std::string& deck, const fs::path& dir) {
  Both b;
  b.one = run_command(culm_exe() + " " + command + " " + deck + " --out " + quote((dir / "one").string()) +
                      " --workers 2 --quiet --json");
  INFO(b.one.output);
  REQUIRE(b.one.exit_code == 0);
  b.mpi = run_command("timeout 300 " + kMpirun + " -n 2 " + culm_exe() + " " + command + " " + deck + " --out " +
                      quote((dir / "mpi").string()) + " --quiet --json");
  INFO(b.mpi.output);
  REQUIRE(b.mpi.exit_code == 0);
  return b;
}

int journal_lines(const fs::path& j) {
  if (!fs::exists(j)) return 0;
  const std::string t = slurp(j);
  return static_cast<int>(std::count(t.begin(), t.end(), '\n'));
}

}  // namespace

TEST_CASE("mpirun -n 2 culm doe: the results of one process, rows in order, F_B bit for bit", "[calib_mpi]") {
  ScratchDir dir("calib_mpi_doe");
  write_file(dir.path / "doe.toml", doe_deck());
  const auto [one, mpi] = one_and_mpi("doe", quote((dir.path / "doe.toml").string()), dir.path);
  INFO(mpi.output);
  CHECK(mpi_json_number(mpi.output, "ranks") == 2);
  CHECK(mpi_json_number(mpi.output, "workers") == 2);
  CHECK(mpi_json_number(mpi.output, "executed") == 4);
  CHECK(mpi_json_number(mpi.output, "failed") == 2);
  const Table t = table(dir.path / "mpi" / "results.csv");
  check_same(without_place(t, 2), table(dir.path / "one" / "results.csv"));
  // both ranks ran points; the runs' folders are complete
  std::map<std::string, int> by_rank;
  for (const auto& r : t.rows) ++by_rank[r[t.column("rank")]];
  CHECK(by_rank.size() == 2);
  for (const auto& r : t.rows) CHECK(fs::is_regular_file(dir.path / "mpi" / "runs" / r[t.column("key")] / "deck.toml"));
  // one process has no such columns
  CHECK(table(dir.path / "one" / "results.csv").column("rank") < 0);
}

TEST_CASE("mpirun -n 2 culm calibrate: the results, tables, report and final deck of one process", "[calib_mpi]") {
  ScratchDir dir("calib_mpi_cal");
  write_file(dir.path / "cal.toml",
             deck_line("internode.toml") + "name = \"small\"\ntarget = 10.0\nseeds = [1, 2, 3]\n"
             "[design]\nkind = \"plackett-burman\"\nruns = 8\n[ascent]\nfine_cap = 4\n[plots]\nenabled = false\n" +
             kCoarse +
             "[[factors]]\nsymbol = \"BDS_I-I\"\npath = \"bonds.internode-internode.disk_scale\"\nlow = 0.9\nhigh = 1.8\n"
             "[[factors]]\nsymbol = \"S_N,I-I\"\npath = \"bonds.internode-internode.normal_stiffness\"\nlow = 5e10\n"
             "high = 25e10\n"
             "[[factors]]\nsymbol = \"nu_I\"\npath = \"materials.internode.poisson\"\nlow = 0.15\nhigh = 0.45\n");
  // the same concurrency (2 runs at once) gives the same fine batches of the ascent
  const auto [one, mpi] = one_and_mpi("calibrate", quote((dir.path / "cal.toml").string()), dir.path);
  INFO(mpi.output);
  CHECK(mpi_json_number(mpi.output, "runs") == mpi_json_number(one.output, "runs"));
  CHECK(mpi_json_number(mpi.output, "mean_F_B_N") == mpi_json_number(one.output, "mean_F_B_N"));
  check_same(without_place(table(dir.path / "mpi" / "results.csv"), 2), table(dir.path / "one" / "results.csv"));
  for (const char* f : {"effects.csv", "ascent.csv", "final.toml", "final-small.toml", "design-small.csv"}) {
    INFO(f);
    CHECK(slurp(dir.path / "mpi" / f) == slurp(dir.path / "one" / f));
  }
  // but the wall time, the runs per minute and the concurrent runs (one process of the kokkos
  // backend runs one at a time, whatever --workers says: calib/sweep.cpp)
  auto report = [](const fs::path& p) {
    std::string o;
    for (const auto& l : lines(slurp(p)))
      if (l.find("wall time") == std::string::npos && l.find("per minute") == std::string::npos &&
          l.find("concurrent runs") == std::string::npos)
        o += l + "\n";
    return o;
  };
  CHECK(report(dir.path / "mpi" / "report.md") == report(dir.path / "one" / "report.md"));
  CHECK(slurp(dir.path / "mpi" / "report.md").find("| concurrent runs | 2 |") != std::string::npos);
}

TEST_CASE("mpirun culm doe killed as a whole job resumes without rerunning a finished run", "[calib_mpi]") {
  ScratchDir dir("calib_mpi_kill");
  write_file(dir.path / "doe.toml", long_doe_deck());
  const std::string deck = quote((dir.path / "doe.toml").string());
  const fs::path out = dir.path / "out", journal = out / "journal.jsonl";
  const std::string sweep = culm_exe() + " doe " + deck + " --out " + quote(out.string()) + " --quiet";
  // each rank writes its pid: mpirun puts each in a process group of its own
  const std::string each = "sh -c " + quote("echo $$ > " + quote(dir.path.string()) + "/pid.$OMPI_COMM_WORLD_RANK; exec " +
                                            sweep);
  const pid_t pid = start(kMpirun + " -n 2 " + each, dir.path / "killed.txt");
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(240);
  while (journal_lines(journal) < 2 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  // the whole job at once, as a batch system cancels it: mpirun and every rank
  std::vector<pid_t> ranks;
  for (int k = 0; k < 2; ++k) ranks.push_back(std::stoi(slurp(dir.path / ("pid." + std::to_string(k)))));
  ::kill(-pid, SIGKILL);
  for (pid_t r : ranks) ::kill(r, SIGKILL);
  int st = 0;
  ::waitpid(pid, &st, 0);
  for (pid_t r : ranks)  // gone, or a zombie where nothing reaps orphans
    for (int k = 0; k < 2000 && ::kill(r, 0) == 0 && !zombie(r); ++k)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const int n1 = journal_lines(journal);
  INFO(slurp(dir.path / "killed.txt"));
  REQUIRE(n1 >= 2);
  REQUIRE(n1 < 24);
  CHECK_FALSE(fs::exists(out / "results.csv"));

  const auto again = run_command("timeout 300 " + kMpirun + " -n 2 " + sweep + " --json");
  INFO(again.output);
  REQUIRE(again.exit_code == 0);
  CHECK(mpi_json_number(again.output, "reused") == n1);
  CHECK(mpi_json_number(again.output, "executed") == 24 - n1);
  std::map<std::string, int> count;
  for (const auto& l : lines(slurp(journal))) ++count[culm::calib::parse_journal_line(l).first];
  CHECK(count.size() == 24);
  for (const auto& [k, n] : count) {
    INFO(k);
    CHECK(n == 1);  // no finished run ran again
  }
  // the same rows as one process
  const auto one = run_command(culm_exe() + " doe " + deck + " --out " + quote((dir.path / "one").string()) + " --quiet");
  REQUIRE(one.exit_code == 0);
  check_same(without_place(table(out / "results.csv"), 2), table(dir.path / "one" / "results.csv"));
}

TEST_CASE("mpirun culm calibrate with a bad deck: every rank exits 2, one message, no hang", "[calib_mpi]") {
  ScratchDir dir("calib_mpi_bad");
  write_file(dir.path / "bad.toml", "bogus = 1\n" + deck_line("internode.toml") +
                                        "target = 10.0\n[[factors]]\npath = \"materials.internode.poisson\"\n"
                                        "low = 0.1\nhigh = 0.2\n");
  // each rank writes its exit status
  const std::string each = "sh -c " + quote(culm_exe() + " calibrate " + quote((dir.path / "bad.toml").string()) +
                                            " --out " + quote((dir.path / "out").string()) + "; echo $? > " +
                                            quote(dir.path.string()) + "/rc.$OMPI_COMM_WORLD_RANK");
  const auto r = run_command("timeout 120 " + kMpirun + " -n 3 " + each);
  INFO(r.output);
  CHECK(r.exit_code == 0);  // the shells' status; 124 would be a hang
  for (int k = 0; k < 3; ++k) {
    INFO("rank " << k);
    CHECK(slurp(dir.path / ("rc." + std::to_string(k))) == "2\n");
  }
  std::size_t copies = 0;
  for (std::size_t at = r.output.find("culm: bad input"); at != std::string::npos;
       at = r.output.find("culm: bad input", at + 1))
    ++copies;
  CHECK(copies == 1);
  CHECK(r.output.find("'bogus'") != std::string::npos);
  CHECK_FALSE(fs::exists(dir.path / "out"));
  // mpirun itself gives the ranks' status
  const auto m = run_command("timeout 120 " + kMpirun + " -n 2 " + culm_exe() + " doe " +
                             quote((dir.path / "bad.toml").string()) + " --out " + quote((dir.path / "out").string()));
  CHECK(m.exit_code == 2);
}

TEST_CASE("mpirun --enable-recovery: a rank killed during its run fails that run with the reason, the rest go on",
          "[calib_mpi]") {
  ScratchDir dir("calib_mpi_dead");
  write_file(dir.path / "doe.toml", long_doe_deck());
  const std::string deck = quote((dir.path / "doe.toml").string());
  const fs::path out = dir.path / "out";
  // each rank writes its pid; rank 2 is killed once runs are going
  const std::string each = "sh -c " + quote("echo $$ > " + quote(dir.path.string()) + "/pid.$OMPI_COMM_WORLD_RANK; exec " +
                                            culm_exe() + " doe " + deck + " --out " + quote(out.string()) +
                                            " --quiet --json --rank-timeout 5");
  const pid_t pid = start("timeout 300 " + kMpirun + " --enable-recovery -n 3 " + each, dir.path / "job.txt");
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(240);
  while (journal_lines(out / "journal.jsonl") < 2 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  const pid_t victim = std::stoi(slurp(dir.path / "pid.2"));
  REQUIRE(::kill(victim, SIGKILL) == 0);
  int st = 0;
  ::waitpid(pid, &st, 0);
  const std::string job = slurp(dir.path / "job.txt");
  INFO(job);
  REQUIRE(WIFEXITED(st));
  CHECK(WEXITSTATUS(st) == 0);
  CHECK(mpi_json_number(job, "runs") == 24);
  CHECK(mpi_json_number(job, "failed") == 1);
  const Table t = table(out / "results.csv");
  int failed = 0;
  for (const auto& r : t.rows)
    if (r[t.column("status")] == "failed") {
      ++failed;
      CHECK(r[t.column("message")].find("rank 2") != std::string::npos);
      CHECK(r[t.column("message")].find("stopped answering") != std::string::npos);
      CHECK(r[t.column("rank")] == "2");
    }
  CHECK(failed == 1);
  // a restart (one process here) reruns the failed run only, and the table is complete
  const auto again = run_command(culm_exe() + " doe " + deck + " --out " + quote(out.string()) + " --quiet --json");
  INFO(again.output);
  REQUIRE(again.exit_code == 0);
  CHECK(mpi_json_number(again.output, "executed") == 1);
  CHECK(mpi_json_number(again.output, "failed") == 0);
}

#endif
