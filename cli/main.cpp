// culm: the command line. Argument parsing and subcommands only; the work is in core/ and calib/.
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <unistd.h>
#include <cstdio>
#include <algorithm>
#include <filesystem>
#include <functional>
#include <iostream>
#include <optional>
#include <sstream>
#include <map>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include <CLI/CLI.hpp>

#include "backends/backend.hpp"
#include "calib/cli_commands.hpp"
#include "calib/cluster.hpp"
#include "core/bend.hpp"
#include "core/check.hpp"
#include "core/compact.hpp"
#include "core/checkpoint.hpp"
#include "core/json.hpp"
#include "core/run.hpp"
#include "core/version.hpp"
#include "culm/config.hpp"

namespace {

struct Common {
  std::string deck;
  std::string out = "out";
  CLI::Option* out_option = nullptr;
  std::vector<std::string> set;
  int threads = 0;
  long seed = -1;
  bool json = false, quiet = false;
  culm::CheckpointOptions checkpoint;
  std::string restart;
};

void add_common(CLI::App* c, Common& o, bool with_out = true) {
  c->add_option("deck", o.deck, "deck file (TOML)")->required();
  if (with_out) o.out_option = c->add_option("--out", o.out, "output folder (default: out)");
  c->add_option("--set", o.set, "override a deck key: KEY=VALUE (dotted path), repeatable");
  c->add_option("--threads", o.threads, "threads (default: all cores)")->check(CLI::Range(1, 4096));
  c->add_option("--seed", o.seed, "random seed (replicates differ only by it)")->check(CLI::Range(0L, 2147483647L));
  c->add_flag("--json", o.json, "print a one-line JSON summary as the last line");
  c->add_flag("--quiet", o.quiet, "no progress");
}

/// --checkpoint-every and --checkpoint-at (docs/checkpoint.md).
void add_checkpointing(CLI::App* c, Common& o) {
  c->add_option("--checkpoint-every", o.checkpoint.every,
                "write DIR/checkpoint.h5 every SECONDS of wall time (and at SIGINT/SIGTERM)")
      ->check(CLI::PositiveNumber);
  c->add_option("--checkpoint-at", o.checkpoint.at,
                "write DIR/checkpoint.h5 after the first step at or past SIM_TIME s, repeatable")
      ->check(CLI::NonNegativeNumber);
}

/// The checkpoint options, and --restart (the output continues in the checkpoint's folder).
void add_restart(CLI::App* c, Common& o) {
  add_checkpointing(c, o);
  c->add_option("--restart", o.restart, "continue from DIR/checkpoint.h5 (the same deck; output into DIR)");
}

culm::RunOptions run_options(const Common& o) {
  culm::RunOptions r;
  r.out_dir = o.out;
  r.threads = o.threads;
  r.quiet = o.quiet;
  r.seed = o.seed;
  r.checkpoint = o.checkpoint;
  if (!o.restart.empty()) {
    // the run continues in the checkpoint's folder
    namespace fs = std::filesystem;
    const fs::path dir = fs::path(o.restart).parent_path().empty() ? fs::path(".") : fs::path(o.restart).parent_path();
    std::error_code ec;
    if (o.out_option && o.out_option->count() > 0 && !fs::equivalent(dir, o.out, ec))
      throw std::invalid_argument("--restart " + o.restart + " continues in " + dir.string() + ", not in --out " +
                                  o.out + " (leave --out out, or give the checkpoint's folder)");
    r.out_dir = dir;
    r.checkpoint.restart = o.restart;
  }
  return r;
}

void print_run(const culm::RunSummary& r, const Common& o, const culm::RunOptions& opt) {
  if (!o.quiet || !o.json) {
    std::printf("ran %lld steps of %.3g s (t = %.6g s) with %lld elements, %lld bonds (%lld broken) in %.2f s: %.3g element-steps/s\n",
                static_cast<long long>(r.steps), r.dt, r.sim_time, static_cast<long long>(r.elements),
                static_cast<long long>(r.bonds), static_cast<long long>(r.broken_tension + r.broken_shear),
                r.wall_s, r.element_steps_per_s);
    if (!r.result.empty()) std::printf("wrote %s\n", r.result.string().c_str());
  }
  if (o.json) {
    culm::Json j;
    j.num("steps", r.steps).num("dt", r.dt).num("time", r.sim_time).num("elements", r.elements)
        .num("bonds", r.bonds).num("bonds_broken", r.broken_tension + r.broken_shear)
        .num("bonds_broken_tension", r.broken_tension).num("bonds_broken_shear", r.broken_shear)
        .num("kinetic_energy_J", r.kinetic_energy).num("wall_s", r.wall_s)
        .num("element_steps_per_s", r.element_steps_per_s).num("bytes", static_cast<double>(r.bytes))
        .obj("phases", culm::phase_json(r.phases, r.rebuilds, r.shifts, r.split)).num("candidate_pairs", r.pairs)
        .num("pairs_touching", r.touching)
        .str("result", r.result.string()).str("backend", culm::backend::name())
        .num("threads", culm::backend::concurrency());
    if (opt.checkpoint.on()) j.obj("checkpoints", culm::checkpoint_json(r.checkpoints));
    std::cout << j.line() << "\n";
  }
}

void print_bend(const culm::BendResult& r, const Common& o, const culm::RunOptions& opt) {
  std::printf("F_B = %.2f N at %.3f mm deflection (%s sample, %lld elements, %lld bonds, %lld broken: %lld tension, %lld shear; %d piece%s)\n",
              r.F_max_N, r.deflection_at_max_mm, r.sample_kind.c_str(), static_cast<long long>(r.elements),
              static_cast<long long>(r.bonds), static_cast<long long>(r.broken_tension + r.broken_shear),
              static_cast<long long>(r.broken_tension), static_cast<long long>(r.broken_shear), r.pieces,
              r.pieces == 1 ? "" : "s");
  if (!r.utilisation.empty()) {
    std::printf("peak bond stress / strength:");
    for (const auto& kv : r.utilisation)
      std::printf(" %s %.2f tension, %.2f shear;", kv.first.c_str(), kv.second.tension, kv.second.shear);
    std::printf("\n");
  }
  if (!r.budget.names.empty()) {
    // the compliance budget (core/budget.hpp): each part's share of the travel
    const culm::ComplianceBudget& b = r.budget;
    std::printf("compliance budget from %.3f to %.3f mm: travel %.4f mm at %+.2f N (%.2f N/mm); parts in mm "
                "(share of the travel):\n",
                1e3 * r.budget_from, 1e3 * r.budget_to, 1e3 * b.dw, b.dF, b.dw > 0 ? 1e-3 * b.dF / b.dw : 0.0);
    for (std::size_t k = 0; k < b.names.size(); ++k)
      std::printf("  %-52s %9.5f  %6.1f %%\n", b.names[k].c_str(), 1e3 * b.travel[k],
                  b.dw != 0 ? 100 * b.travel[k] / b.dw : 0.0);
    std::printf("  %-52s %9.5f  %6.1f %%\n", "sum (the rest: sliding, rolling friction, damping, inertia)",
                1e3 * b.accounted(), b.dw != 0 ? 100 * b.accounted() / b.dw : 0.0);
  }
  std::printf("%lld steps of %.3g s in %.1f s: %.3g element-steps/s\n", static_cast<long long>(r.steps), r.dt,
              r.wall_s, r.element_steps_per_s);
  if (!r.result.empty()) std::printf("wrote %s, curve.csv\n", r.result.string().c_str());
  if (o.json) {
    culm::Json j = culm::bend_json(r);
    if (opt.checkpoint.on()) j.obj("checkpoints", culm::checkpoint_json(r.checkpoints));
    std::cout << j.line() << "\n";
  }
}

void print_compact(const culm::CompactResult& r, const Common& o, const culm::RunOptions&) {
  std::printf("compacted %.4g kg to %.4g kg/m3 (%s) at a peak pressure of %.4g Pa; relaxation ratio %.3f (Maxwell time %.3g s), "
              "spring-back %.3f, %.4g J/kg; %lld elements, %lld bonds, %lld broken\n",
              r.mass_kg, r.density_reached, r.reached ? "target reached" : "target NOT reached", r.peak_pressure_Pa,
              r.relaxation_ratio, r.maxwell_time_s, r.spring_back, r.energy_J_per_kg, static_cast<long long>(r.elements),
              static_cast<long long>(r.bonds), static_cast<long long>(r.broken_tension + r.broken_shear));
  std::printf("%lld steps of %.3g s in %.1f s: %.3g element-steps/s\n", static_cast<long long>(r.steps), r.dt, r.wall_s,
              r.element_steps_per_s);
  if (!r.result.empty()) std::printf("wrote %s, compaction.csv, profile.csv\n", r.result.string().c_str());
  if (o.json) std::cout << culm::compact_json(r).line() << "\n";
}

int guarded(const std::function<int()>& f) {
  try {
    return f();
  } catch (const culm::DeckError& e) {
    std::cerr << "culm: bad input: " << e.what() << "\n";
    return 2;
  } catch (const std::invalid_argument& e) {
    std::cerr << "culm: bad input: " << e.what() << "\n";
    return 2;
  } catch (const culm::NumericalError& e) {
    std::cerr << "culm: " << e.what() << "\n";
    return 3;
  } catch (const culm::Interrupted& e) {
    std::cerr << "culm: " << e.what() << "\n";
    return 128 + e.signal;   // as a shell reports a process ended by the signal
  } catch (const std::exception& e) {
    std::cerr << "culm: error: " << e.what() << "\n";
    return 1;
  }
}

}  // namespace

#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
extern "C" int culm_omp_env_preset;   // backends/omp_env.c
constexpr int kOmpEnvSentinel = 7;      // its OMP_MAX_TASK_PRIORITY
#endif

/// `culm keys`: the keys that the readers of the given decks ask for, with their kind,
/// default and range, as the validator records them (docs/deck-keys.md is its output).
int list_keys(const std::vector<std::string>& files, bool markdown) {
  std::vector<culm::KeyUse> uses;
  culm::record_keys(&uses);
  struct Stop {
    ~Stop() { culm::record_keys(nullptr); }
  } stop;
  for (const auto& f : files) {
    culm::Deck deck = culm::Deck::load(f);
    if (culm::calib::is_sweep_deck(deck)) {
      // a doe or calibrate deck: its dry run (culm check's) reads every key, writes nothing
      const int rc = culm::calib::cmd_check_sweep(deck, "keys-dry-run", false, -1, true);
      if (rc != 0) return rc;
    } else {
      culm::check_deck(deck);
    }
  }
  // one row per table and key; defaults and ranges that other keys set are listed as such
  struct Row {
    std::string kind;
    std::set<std::string> defs, ranges;
  };
  std::map<std::pair<std::string, std::string>, Row> rows;
  std::set<std::pair<std::string, std::string>> probed;
  for (const auto& u : uses) {
    if (u.kind == "probe") {
      probed.insert({u.table, u.key});
      continue;
    }
    Row& r = rows[{u.table, u.key}];
    if (r.kind.empty() || r.kind == "table") r.kind = u.kind;
    r.defs.insert(u.def.empty() ? "required" : u.def);
    if (!u.range.empty()) r.ranges.insert(u.range);
  }
  const auto joined = [](const std::set<std::string>& v, const char* sep) {
    std::string out;
    for (const auto& x : v) out += (out.empty() ? "" : sep) + x;
    return out;
  };
  // a key that a reader reads only where the deck has it is optional, not required
  for (auto& [k, r] : rows)
    if (probed.count(k) && r.defs.erase("required")) r.defs.insert("optional");
  const auto def_of = [&](const Row& r) {
    return r.defs.size() == 1 ? *r.defs.begin() : std::string("set from other keys");
  };
  if (!markdown) {
    for (const auto& [k, r] : rows)
      if (r.kind != "table" && r.kind != "tables")
        std::cout << k.first << "\t" << k.second << "\t" << r.kind << "\t" << def_of(r) << "\t"
                  << joined(r.ranges, " | ") << "\n";
    return 0;
  }
  std::cout << "# Deck keys\n\n"
               "Generated by `culm keys --markdown` from the examples (tests/deck_keys.sh regenerates it and\n"
               "CI checks it): every key the validator reads, its kind, its default (\"required\" where a deck\n"
               "must give it; several where other keys set it) and the values it accepts. What each key\n"
               "means, and its unit, is in [decks.md](decks.md).\n";
  std::string table = "\x01";
  for (const auto& [k, r] : rows) {
    if (r.kind == "table" || r.kind == "tables") continue;
    if (k.first != table) {
      table = k.first;
      std::string head = table.empty() ? "top level" : table;
      if (head.rfind("stages[].", 0) == 0) head = "stages." + head.substr(9);
      if (head.size() > 2 && head.compare(head.size() - 2, 2, "[]") == 0) head = "[[" + head.substr(0, head.size() - 2) + "]]";
      else if (!table.empty()) head = "[" + head + "]";
      std::cout << "\n## " << head << "\n\n| key | kind | default | accepts |\n|---|---|---|---|\n";
    }
    std::cout << "| `" << k.second << "` | " << r.kind << " | " << def_of(r) << " | "
              << joined(r.ranges, "; ") << " |\n";
  }
  return 0;
}

int main(int argc, char** argv) {
#if CULM_BACKEND_ID == CULM_BACKEND_OPENMP
  // How OpenMP threads wait between the step's loops. Spinning without bound (libgomp's
  // active policy) makes 2 threads many times slower than 1 when another process holds a
  // core; sleeping at once (passive) costs a futex wake of every thread at each loop, about
  // 10 us on this kind of VM, 4 to 5 loops a step. So: passive with a short spin of 1000
  // pause iterations (about 20 us) first, enough to bridge the gap between two loops of a
  // step; oversubscribed teams do not spin at all (libgomp's throttled count is 0 under
  // passive). libgomp reads both once, as it loads. backends/omp_env.c sets them before that
  // (unless the user chose either), and its sentinel says whether libgomp read them; where
  // it did not, set them and start again (a second load of the program, about 13 ms).
  // Under valgrind /proc/self/exe is valgrind's tool, which refuses to start directly: no
  // restart there (its preload library names it).
  const bool preset = culm_omp_env_preset && omp_get_max_task_priority() == kOmpEnvSentinel;
  const bool user_chose = !culm_omp_env_preset && (std::getenv("OMP_WAIT_POLICY") || std::getenv("GOMP_SPINCOUNT"));
  const char* preload = std::getenv("LD_PRELOAD");
  const bool valgrind = preload && std::strstr(preload, "vgpreload");
  if (!preset && !user_chose && !std::getenv("CULM_NO_REEXEC") && !valgrind) {
    setenv("OMP_WAIT_POLICY", "passive", 1);
    setenv("GOMP_SPINCOUNT", "1000", 1);
    setenv("CULM_NO_REEXEC", "1", 1);
    execv("/proc/self/exe", argv);  // returns only on failure: then go on as we are
  }
#endif
  culm::backend::ScopeGuard guard(argc, argv);
  CLI::App app{"culm: DEM for bonded sphero-cylinder stalk models"};
  app.require_subcommand(0, 1);
  app.footer("Every option of a command: culm COMMAND --help. Decks: docs/decks.md; output: docs/output.md;\n"
             "calibration: docs/calibration.md; the rest: README.md.");
  bool version = false;
  app.add_flag("--version", version, "print version, git hash and backend");

  Common run_o, bend_o, check_o, doe_o, cal_o, compact_o;
  auto* run = app.add_subcommand("run", "run a scene deck: particles, geometries with motion, bonds, output");
  add_common(run, run_o);
  add_restart(run, run_o);
  auto* bend = app.add_subcommand("bend", "four-point bending of one sample; prints F_B and where it occurred");
  add_common(bend, bend_o);
  add_restart(bend, bend_o);
  auto* compact = app.add_subcommand(
      "compact", "compact a scene deck's particles with its [compaction] plunger: pressure against density (docs/bales.md)");
  add_common(compact, compact_o);
  Common resume_o;
  std::string resume_dir;
  auto* resume =
      app.add_subcommand("resume", "continue the run whose checkpoint is DIR/checkpoint.h5 (its deck and command)");
  resume->add_option("dir", resume_dir, "the run's output folder")->required();
  resume->add_option("--threads", resume_o.threads, "threads (default: all cores)")->check(CLI::Range(1, 4096));
  resume->add_flag("--json", resume_o.json, "print a one-line JSON summary as the last line");
  resume->add_flag("--quiet", resume_o.quiet, "no progress");
  add_checkpointing(resume, resume_o);
  auto* check = app.add_subcommand("check", "validate and resolve a deck, print derived quantities, run nothing");
  add_common(check, check_o, false);
  std::vector<std::string> keys_decks;
  bool keys_markdown = false;
  auto* keys = app.add_subcommand("keys", "list the deck keys the validator reads in the given decks (docs/deck-keys.md)");
  keys->add_option("decks", keys_decks, "decks of any kind (scene, bending, doe, calibrate)")->required()->check(CLI::ExistingFile);
  keys->add_flag("--markdown", keys_markdown, "print the reference of docs/deck-keys.md instead of tab-separated lines");
  auto* doe = app.add_subcommand("doe", "a batch of bending runs from a design; results.csv");
  add_common(doe, doe_o);
  auto* cal = app.add_subcommand("calibrate", "screening, effect analysis and steepest ascent; report.md");
  add_common(cal, cal_o);
  // doe and calibrate: runs at once, threads of a run, and under mpirun how long a rank
  // may be silent (calib/cluster.hpp)
  int doe_workers = 0, cal_workers = 0;
  double doe_timeout = 60, cal_timeout = 60;
  for (auto [c, workers, timeout] : {std::make_tuple(doe, &doe_workers, &doe_timeout),
                                     std::make_tuple(cal, &cal_workers, &cal_timeout)}) {
    c->add_option("--workers", *workers, "concurrent runs (default: all cores; under mpirun 1 per rank)")
        ->check(CLI::Range(1, 4096));
    c->get_option("--threads")->description("threads of each run (default 1)");
    c->add_option("--rank-timeout", *timeout,
                  "under mpirun: seconds a rank running a point may be silent before it counts as dead (default 60)")
        ->check(CLI::Range(0.1, 1e6));
  }

  // Under mpirun every rank parses this command line: only rank 0 says what is wrong with it.
  const bool mute = culm::calib::launched_rank() > 0;
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    const int rc = mute ? e.get_exit_code() : app.exit(e);
    return rc == 0 ? 0 : 2;
  }
  if (version) {
    std::cout << "culm " << culm::version_string() << "\n";
    return 0;
  }

  // `culm run` and `culm bend`: the deck, the run, its summary
  const auto protocol = [&](const Common& o, auto run_it, auto print) {
    return guarded([&] {
      culm::backend::set_threads(o.threads);
      culm::Deck deck = culm::Deck::load(o.deck, o.set);
      const culm::RunOptions opt = run_options(o);
      print(run_it(deck, opt), o, opt);
      return 0;
    });
  };
  // `culm run` of a scene, or of a scene with a [compaction] section: the compaction
  // protocol (docs/bales.md), which `culm compact` requires
  const auto run_deck = [&](const Common& o, bool compaction_only) {
    return guarded([&] {
      culm::backend::set_threads(o.threads);
      culm::Deck deck = culm::Deck::load(o.deck, o.set);
      const bool compaction = culm::is_compaction_deck(deck);
      if (compaction_only && !compaction)
        throw culm::DeckError(deck.file + ": culm compact needs a [compaction] section (docs/bales.md)");
      const culm::RunOptions opt = run_options(o);
      if (compaction) print_compact(culm::run_compaction(deck, opt), o, opt);
      else print_run(culm::run_scene(deck, opt), o, opt);
      return 0;
    });
  };
  if (*run) return run_deck(run_o, false);
  if (*compact) return run_deck(compact_o, true);
  if (*bend) return protocol(bend_o, culm::run_bend, print_bend);
  if (*resume) {
    return guarded([&] {
      culm::backend::set_threads(resume_o.threads);
      // the deck, command and checkpoint options the checkpoint holds (given ones replace them)
      resume_o.restart = (std::filesystem::path(resume_dir) / "checkpoint.h5").string();
      const culm::CheckpointHeader h = culm::read_checkpoint_header(resume_o.restart);
      culm::Deck deck = culm::Deck::parse_string(h.deck, h.deck_file);
      if (resume_o.checkpoint.every <= 0 && resume_o.checkpoint.at.empty()) {
        resume_o.checkpoint.every = h.every;
        resume_o.checkpoint.at = h.at;
      }
      const culm::RunOptions opt = run_options(resume_o);
      if (h.protocol == "bend") print_bend(culm::run_bend(deck, opt), resume_o, opt);
      else print_run(culm::run_scene(deck, opt), resume_o, opt);
      return 0;
    });
  }
  if (*check) {
    return guarded([&] {
      culm::Deck deck = culm::Deck::load(check_o.deck, check_o.set);
      if (culm::calib::is_sweep_deck(deck)) return culm::calib::cmd_check_sweep(deck, "out", check_o.json, check_o.seed);
      const culm::CheckReport rep = culm::check_deck(deck, check_o.seed);
      std::cout << rep.text;
      if (check_o.json) std::cout << rep.json.line() << "\n";
      return 0;
    });
  }
  if (*keys) return guarded([&] { return list_keys(keys_decks, keys_markdown); });
  if (*doe || *cal) {
    const bool is_doe = doe->parsed();
    const Common& o = is_doe ? doe_o : cal_o;
    // Started by mpirun, the ranks join one MPI job: rank 0 runs the sweep, the others run
    // the points it sends them (calib/cluster.hpp). Otherwise this is one process as ever.
    std::optional<culm::calib::Cluster> cluster;
    try {
      cluster.emplace(argc, argv, is_doe ? doe_timeout : cal_timeout);
    } catch (const std::exception& e) {
      if (!mute) std::cerr << "culm: " << e.what() << "\n";
      return 2;
    }
    if (cluster->joined() && cluster->rank() > 0) {
      try {
        return cluster->work(culm::calib::run_point_message);
      } catch (const std::exception& e) {
        std::cerr << "culm: rank " << cluster->rank() << ": " << e.what() << "\n";
        cluster->abort(1);
      }
    }
    const int rc = guarded([&] {
      culm::Deck deck = culm::Deck::load(o.deck, o.set);
      culm::calib::SweepOptions so{is_doe ? doe_workers : cal_workers, std::max(1, o.threads), false, &*cluster};
      so.seed = o.seed;
      return is_doe ? culm::calib::cmd_doe(deck, o.out, so, o.quiet, o.json)
                    : culm::calib::cmd_calibrate(deck, o.out, so, o.quiet, o.json);
    });
    try {
      return cluster->finish(rc);
    } catch (const std::exception& e) {
      std::cerr << "culm: " << e.what() << "\n";
      cluster->abort(1);
    }
  }
  std::cout << app.help();
  return 0;
}
