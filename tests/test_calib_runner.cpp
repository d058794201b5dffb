// Job runner and journal: ordering, failures, the JSON Lines codec, cut-off journals, and a
// real kill-and-resume of a sweep in a forked child.
#include <catch2/catch.hpp>

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "calib/runner.hpp"

using namespace culm::calib;
namespace fs = std::filesystem;

namespace {

fs::path fresh_dir(const std::string& tag) {
  static int counter = 0;
  const fs::path d = fs::temp_directory_path() /
                     ("culm_test_runner_" + std::to_string(::getpid()) + "_" + tag + "_" + std::to_string(counter++));
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

bool same_double(double a, double b) {
  if (std::isnan(a) || std::isnan(b)) return std::isnan(a) && std::isnan(b);
  return std::memcmp(&a, &b, sizeof a) == 0;  // bit-exact, so -0.0 != 0.0
}

bool same(const JobResult& a, const JobResult& b) {
  if (a.status != b.status || a.message != b.message || a.values.size() != b.values.size()) return false;
  for (const auto& [k, v] : a.values) {
    const auto it = b.values.find(k);
    if (it == b.values.end() || !same_double(v, it->second)) return false;
  }
  return true;
}

std::string slurp(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

std::vector<std::string> lines_of(const fs::path& p) {
  std::vector<std::string> out;
  std::istringstream in(slurp(p));
  std::string l;
  while (std::getline(in, l)) out.push_back(l);
  return out;
}

// Appends one line with a single write(): safe from several threads and across a kill.
void mark(const fs::path& file, const std::string& text) {
  const int fd = ::open(file.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd < 0) return;
  const std::string l = text + "\n";
  [[maybe_unused]] const ssize_t n = ::write(fd, l.data(), l.size());
  ::close(fd);
}

// Deterministic result of sweep job i (independent of which process or thread runs it).
JobResult expected_result(int i) {
  JobResult r;
  r.status = i % 4 == 3 ? "numerical" : "ok";
  r.values = {{"i", double(i)}, {"root", std::sqrt(double(i))}, {"third", i / 3.0}, {"F_max", 100.0 + 1e-7 * i}};
  if (i % 5 == 0) r.values["nan"] = std::numeric_limits<double>::quiet_NaN();
  r.message = "run \"" + std::to_string(i) + "\"\tdone\n";
  return r;
}

std::string sweep_key(int i) { return "stage1/run-" + std::to_string(100 + i); }

// The sweep: each job takes ~50 ms, logs "start KEY" and "end KEY" to count_file; job 11 throws.
std::vector<Job> sweep_jobs(int n, const fs::path& count_file) {
  std::vector<Job> jobs;
  for (int i = 0; i < n; ++i) {
    const std::string key = sweep_key(i);
    jobs.push_back({key, [i, key, count_file]() {
                      mark(count_file, "start " + key);
                      std::this_thread::sleep_for(std::chrono::milliseconds(50));
                      if (i == 11) {
                        mark(count_file, "end " + key);
                        throw std::runtime_error("diverged at step 11");
                      }
                      JobResult r = expected_result(i);
                      mark(count_file, "end " + key);
                      return r;
                    }});
  }
  return jobs;
}

std::map<std::string, int> count_marks(const fs::path& file, const std::string& what) {
  std::map<std::string, int> c;
  if (!fs::exists(file)) return c;
  for (const auto& l : lines_of(file))
    if (l.rfind(what + " ", 0) == 0) ++c[l.substr(what.size() + 1)];
  return c;
}

}  // namespace

TEST_CASE("Runner returns results in job order, exceptions become 'failed' records and the sweep goes on",
          "[calib][runner]") {
  const fs::path dir = fresh_dir("order");
  std::vector<Job> jobs;
  for (int i = 0; i < 20; ++i)
    jobs.push_back({"job" + std::to_string(i), [i]() -> JobResult {
                      // later jobs finish first, so finishing order differs from job order
                      std::this_thread::sleep_for(std::chrono::milliseconds(2 * (20 - i) % 7));
                      if (i == 7) throw std::runtime_error("boom 7");
                      if (i == 9) throw 42;
                      return {"ok", {{"i", double(i)}}, ""};
                    }});
  std::vector<size_t> done_counts;
  std::set<size_t> indices;
  Runner runner(dir / "journal.jsonl", 4);
  const auto res = runner.run(jobs, [&](const JobProgress& p) {
    done_counts.push_back(p.done);
    indices.insert(p.index);
    CHECK(p.total == 20u);
    CHECK_FALSE(p.reused);
  });
  REQUIRE(res.size() == 20u);
  for (int i = 0; i < 20; ++i) {
    INFO("job " << i);
    if (i == 7) {
      CHECK(res[i].status == "failed");
      CHECK(res[i].message == "boom 7");
    } else if (i == 9) {
      CHECK(res[i].status == "failed");
      CHECK(res[i].message == "unknown exception");
    } else {
      CHECK(res[i].status == "ok");
      CHECK(res[i].values.at("i") == i);
    }
  }
  CHECK(runner.executed() == 20);
  CHECK(runner.reused() == 0);
  REQUIRE(done_counts.size() == 20u);
  for (size_t n = 0; n < 20; ++n) CHECK(done_counts[n] == n + 1);
  CHECK(indices.size() == 20u);
  CHECK(lines_of(dir / "journal.jsonl").size() == 20u);

  // second run: everything from the journal, identical results
  Runner again(dir / "journal.jsonl", 4);
  const auto res2 = again.run(jobs);
  CHECK(again.executed() == 0);
  CHECK(again.reused() == 20);
  for (int i = 0; i < 20; ++i) CHECK(same(res[i], res2[i]));

  // retry_failed reruns the two failed jobs only
  Runner retry(dir / "journal.jsonl", 2, true);
  retry.run(jobs);
  CHECK(retry.executed() == 2);
  CHECK(retry.reused() == 18);

  // no journal
  Runner plain("", 3);
  const auto res3 = plain.run(jobs);
  CHECK(plain.executed() == 20);
  for (int i = 0; i < 20; ++i) CHECK(same(res[i], res3[i]));

  std::vector<Job> dup{{"a", [] { return JobResult{"ok", {}, ""}; }}, {"a", [] { return JobResult{"ok", {}, ""}; }}};
  CHECK_THROWS_AS(plain.run(dup), std::invalid_argument);
  fs::remove_all(dir);
}

TEST_CASE("Journal records round-trip bit-exactly through JSON (escapes, UTF-8, NaN/inf, -0, subnormals)",
          "[calib][runner]") {
  JobResult r;
  r.status = "numerical";
  r.message = std::string("quote \" backslash \\ newline \n tab \t ctrl \x01 \x1f slash / mu \xC2\xB5 end");
  r.values = {{"nan", std::numeric_limits<double>::quiet_NaN()},
              {"inf", std::numeric_limits<double>::infinity()},
              {"-inf", -std::numeric_limits<double>::infinity()},
              {"negzero", -0.0},
              {"tiny", 4.9406564584124654e-324},
              {"max", std::numeric_limits<double>::max()},
              {"tenth", 0.1},
              {"third", 1.0 / 3.0},
              {"weird \"name\"", -1.5e10}};
  const std::string key = "stage \"1\"\\run\n7";
  const std::string line = journal_line(key, r);
  CHECK(line.find('\n') == std::string::npos);  // one record, one line
  const auto back = parse_journal_line(line);
  CHECK(back.first == key);
  CHECK(same(back.second, r));

  // hand-written record: \u escapes incl. a surrogate pair, unknown members, spaces, null
  const auto hw = parse_journal_line(
      R"( { "extra" : [1, {"x": true}, null], "key" : "k\u00e9\ud83d\ude00", "status":"ok",
            "values" : { "a" : -2.5E-3, "b" : null }, "message" : "\/" } )");
  CHECK(hw.first == "k\xC3\xA9\xF0\x9F\x98\x80");
  CHECK(hw.second.values.at("a") == -2.5e-3);
  CHECK(std::isnan(hw.second.values.at("b")));
  CHECK(hw.second.message == "/");
  CHECK_THROWS_AS(parse_journal_line(R"({"key":"k","status":"ok")"), std::runtime_error);
  CHECK_THROWS_AS(parse_journal_line(R"({"key":"k"})"), std::runtime_error);
  CHECK_THROWS_AS(parse_journal_line(R"({"key":"k","status":"ok","values":{"a":+1}})"), std::runtime_error);
  CHECK_THROWS_AS(parse_journal_line(R"({"key":"k","status":"ok"} x)"), std::runtime_error);
}

TEST_CASE("A journal cut off mid-record: the partial last line is ignored and repaired, a bad middle line is an error",
          "[calib][runner]") {
  const fs::path dir = fresh_dir("cut");
  const fs::path j = dir / "journal.jsonl";
  const JobResult a{"ok", {{"F", 1.0}}, ""}, b{"ok", {{"F", 2.0}}, ""};
  const std::string full = journal_line("a", a) + "\n" + journal_line("b", b) + "\n";
  const std::string partial = journal_line("c", JobResult{"ok", {{"F", 3.0}}, ""});
  std::ofstream(j, std::ios::binary) << full << partial.substr(0, partial.size() / 2);
  CHECK(read_journal(j).size() == 2u);

  int ran_c = 0;
  std::vector<Job> jobs{{"a", [] { return JobResult{"ok", {{"F", -1.0}}, ""}; }},
                        {"b", [] { return JobResult{"ok", {{"F", -1.0}}, ""}; }},
                        {"c", [&ran_c] {
                           ++ran_c;
                           return JobResult{"ok", {{"F", 3.0}}, ""};
                         }}};
  Runner runner(j, 2);
  const auto res = runner.run(jobs);
  CHECK(runner.reused() == 2);
  CHECK(runner.executed() == 1);
  CHECK(ran_c == 1);
  CHECK(res[0].values.at("F") == 1.0);  // from the journal, not rerun
  CHECK(res[1].values.at("F") == 2.0);
  CHECK(res[2].values.at("F") == 3.0);
  // the cut-off bytes are gone and the new record sits on its own line
  CHECK(slurp(j) == full + journal_line("c", JobResult{"ok", {{"F", 3.0}}, ""}) + "\n");

  // a damaged record that is not the last one is an error naming the line
  std::ofstream(j, std::ios::binary) << journal_line("a", a) << "\n{\"key\":\"b\",\"stat\n" << journal_line("c", a) << "\n";
  CHECK_THROWS_WITH(Runner(j, 1).run(jobs), Catch::Contains("journal.jsonl:2:"));
  CHECK_THROWS_WITH(read_journal(j), Catch::Contains("journal.jsonl:2:"));
  fs::remove_all(dir);
}

TEST_CASE("A journal is locked while a sweep runs: a second sweep on it is refused", "[calib][runner]") {
  const fs::path dir = fresh_dir("lock");
  const fs::path j = dir / "journal.jsonl";
  std::string inner_error;
  std::vector<Job> jobs{{"outer", [&] {
                           try {
                             Runner(j, 1).run({{"inner", [] { return JobResult{"ok", {}, ""}; }}});
                           } catch (const std::runtime_error& e) {
                             inner_error = e.what();
                           }
                           return JobResult{"ok", {}, ""};
                         }}};
  Runner(j, 1).run(jobs);
  CHECK_THAT(inner_error, Catch::Contains("in use"));
  fs::remove_all(dir);
}

TEST_CASE("A sweep killed (SIGKILL) halfway and restarted gives the uninterrupted results and reruns no finished job",
          "[calib][runner][resume]") {
  constexpr int n_jobs = 24, workers = 4;
  const fs::path dir = fresh_dir("resume");

  // (reference) uninterrupted sweep
  Runner ref_runner(dir / "ref.jsonl", workers);
  const auto ref = ref_runner.run(sweep_jobs(n_jobs, dir / "ref_count.txt"));
  REQUIRE(ref_runner.executed() == n_jobs);
  CHECK(ref[11].status == "failed");
  CHECK(ref[11].message == "diverged at step 11");
  for (int i = 0; i < n_jobs; ++i)
    if (i != 11) CHECK(same(ref[i], expected_result(i)));

  // first attempt in a child process, killed once about half the jobs are journaled
  const fs::path journal = dir / "sweep.jsonl";
  const fs::path count1 = dir / "count1.txt";
  const pid_t pid = ::fork();
  REQUIRE(pid >= 0);
  if (pid == 0) {
    try {
      Runner(journal, workers).run(sweep_jobs(n_jobs, count1));
    } catch (...) {
      ::_exit(2);
    }
    ::_exit(0);
  }
  bool killed = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  while (std::chrono::steady_clock::now() < deadline) {
    const std::string text = fs::exists(journal) ? slurp(journal) : std::string();
    if (std::count(text.begin(), text.end(), '\n') >= n_jobs / 2) {
      killed = ::kill(pid, SIGKILL) == 0;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  int wstatus = 0;
  ::waitpid(pid, &wstatus, 0);
  REQUIRE(killed);
  REQUIRE(WIFSIGNALED(wstatus));  // it was really killed, not finished
  CHECK(WTERMSIG(wstatus) == SIGKILL);

  const auto journaled = read_journal(journal);
  const int n_journaled = static_cast<int>(journaled.size());
  INFO("journaled by the killed sweep: " << n_journaled);
  REQUIRE(n_journaled >= n_jobs / 2);
  REQUIRE(n_journaled < n_jobs);

  // restart in this process
  const fs::path count2 = dir / "count2.txt";
  Runner resumed(journal, workers);
  const auto res = resumed.run(sweep_jobs(n_jobs, count2));

  // (a) same results as the uninterrupted sweep
  REQUIRE(res.size() == ref.size());
  for (int i = 0; i < n_jobs; ++i) {
    INFO("job " << i);
    CHECK(same(res[i], ref[i]));
  }
  // (b) the restart executed exactly the jobs not journaled
  CHECK(resumed.reused() == n_journaled);
  CHECK(resumed.executed() == n_jobs - n_journaled);
  const auto start2 = count_marks(count2, "start");
  CHECK(static_cast<int>(start2.size()) == n_jobs - n_journaled);
  for (const auto& [key, n] : start2) {
    CHECK(n == 1);
    CHECK(journaled.count(key) == 0);  // no journaled job ran again
  }
  // (c) no job ran twice to completion: the final journal holds every key once, and a job
  // completed in both processes only if the kill hit between its end and its journal record
  std::map<std::string, int> in_journal;
  for (const auto& l : lines_of(journal)) ++in_journal[parse_journal_line(l).first];
  CHECK(static_cast<int>(in_journal.size()) == n_jobs);
  for (const auto& [key, n] : in_journal) CHECK(n == 1);
  const auto end1 = count_marks(count1, "end"), end2 = count_marks(count2, "end");
  int caught_in_window = 0;
  for (int i = 0; i < n_jobs; ++i) {
    const std::string key = sweep_key(i);
    const int e1 = end1.count(key) ? end1.at(key) : 0, e2 = end2.count(key) ? end2.at(key) : 0;
    INFO(key);
    CHECK(e1 <= 1);
    CHECK(e2 <= 1);
    CHECK(e1 + e2 >= 1);
    if (journaled.count(key)) CHECK(e2 == 0);
    if (e1 + e2 == 2) ++caught_in_window;
  }
  CHECK(caught_in_window <= workers);
  fs::remove_all(dir);
}
