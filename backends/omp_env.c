/* culm: how OpenMP threads wait, set before libgomp reads its environment.
 *
 * libgomp reads OMP_WAIT_POLICY and GOMP_SPINCOUNT once, in its own constructor, before
 * main() runs (cli/main.cpp says why culm wants passive waiting with a short spin). This
 * library's constructor sets them first, unless the user chose either: the dynamic loader
 * runs the constructors of libraries that do not depend on each other in the reverse of
 * their load order, and culm's executable names libgomp before this library. It also sets
 * OMP_MAX_TASK_PRIORITY to a sentinel (culm runs no OpenMP tasks), through which main()
 * checks that libgomp did read the settings; where it did not (another loader or link
 * order), main() restarts the program with them set, as it always did before.
 *
 * Only libc is used: setenv works here because libc, a dependency, is initialised first. */
#include <stdlib.h>

/* 1 when the constructor set the variables (the user had set neither policy variable). */
int culm_omp_env_preset = 0;

__attribute__((constructor)) static void culm_omp_env(void) {
  if (getenv("OMP_WAIT_POLICY") || getenv("GOMP_SPINCOUNT") || getenv("OMP_MAX_TASK_PRIORITY")) return;
  setenv("OMP_WAIT_POLICY", "passive", 1);
  setenv("GOMP_SPINCOUNT", "1000", 1);
  setenv("OMP_MAX_TASK_PRIORITY", "7", 1);
  culm_omp_env_preset = 1;
}
