"""The exact corrector's solve for several right-hand sides (codegen/c/driver.c
``factors_solve``: up to eight at a time in a vector's lanes, a lone one by klu_l_solve)
gives klu_l_solve's values bit for bit: on a random matrix whose block triangular form
has blocks of several sizes and off-diagonal entries, with KLU's row scaling and without
(the corrector refactors unscaled), for 1 to 13 right-hand sides, built for the baseline
and for AVX2.  (The sensitivity runs that use it: tools/digests.py's native sensitivity
digests.)"""
import platform
import subprocess
from pathlib import Path

import pytest

DRIVER = Path(__file__).resolve().parents[1] / "crashdae" / "codegen" / "c" / "driver.c"
BEGIN = "/* ---- KLU's solve, several right-hand sides in the lanes of a vector"
END = "/* ---- the sensitivities' corrector: one exact Newton step"

HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <klu.h>
#define WIDE_LOOPS
/* SOLVE */
/* a random n x n matrix in compressed columns, reducible: blocks of sizes 1-7 on the
 * diagonal (each dense enough to factor), entries above them, none below */
static unsigned long state = 12345;
static double uniform(void) {
  state = state * 6364136223846793005UL + 1442695040888963407UL;
  return (double)(state >> 11) / 9007199254740992.0;
}
int main(void) {
  enum { N = 60 };
  static SuiteSparse_long Ap[N + 1], Ai[N * N];
  static double Ax[N * N], B[N * 13], C[N * 13];
  SuiteSparse_long start[N], nz = 0;
  for (int k = 0, size; k < N; k += size) {
    size = 1 + (int)(uniform() * 7);
    if (k + size > N) size = N - k;
    for (int j = k; j < k + size; j++) start[j] = k;
  }
  for (int j = 0; j < N; j++) {
    Ap[j] = nz;
    for (int i = 0; i < N; i++) {
      int inside = i >= start[j] && start[i] == start[j];
      if (i == j || (inside && uniform() < 0.6) || (i < start[j] && uniform() < 0.08)) {
        Ai[nz] = i;
        Ax[nz++] = (i == j ? 4.0 : 0.0) + (uniform() - 0.5) * 3.0;
      }
    }
  }
  Ap[N] = nz;
  int failures = 0;
  for (int scaled = 0; scaled < 2; scaled++) {
    klu_l_common common;
    klu_l_defaults(&common);
    klu_l_symbolic *S = klu_l_analyze(N, Ap, Ai, &common);
    klu_l_numeric *F = klu_l_factor(Ap, Ai, Ax, S, &common);
    if (!S || !F || S->nblocks < 3 || F->nzoff == 0) { printf("bad test matrix\n"); return 2; }
    if (!scaled) {                  /* the corrector's refactorisation: KLU drops the scale */
      common.scale = -1;
      for (SuiteSparse_long p = 0; p < nz; p++) Ax[p] *= 1.0 + 0.1 * uniform();
      klu_l_refactor(Ap, Ai, Ax, S, F, &common);
    }
    void *lanes = aligned_alloc(64, N * 8 * sizeof(double));
    for (int ns = 1; ns <= 13; ns++) {
      for (int i = 0; i < N * ns; i++) B[i] = C[i] = uniform() - 0.5;
      if (!klu_l_solve(S, F, N, ns, B, &common) || !factors_solve(S, F, ns, C, lanes, &common)
          || memcmp(B, C, sizeof(double) * N * ns)) {
        printf("differ: scaled %d, %d right-hand sides\n", scaled, ns);
        failures++;
      }
    }
    printf("scaled %d: %ld blocks, %ld off-diagonal entries, Rs %s\n", scaled,
           (long)S->nblocks, (long)F->nzoff, F->Rs ? "kept" : "none");
    free(lanes);
    klu_l_free_numeric(&F, &common);
    klu_l_free_symbolic(&S, &common);
  }
  return failures != 0;
}
"""


def _solve_code() -> str:
    text = DRIVER.read_text()
    return text[text.index(BEGIN):text.index(END)]


@pytest.mark.parametrize("flags", [(), ("-mavx2",)], ids=["baseline", "avx2"])
def test_the_lane_solve_is_klus_bit_for_bit(tmp_path, flags):
    if flags and platform.machine() != "x86_64":
        pytest.skip("AVX2 is x86-64's")
    source = tmp_path / "harness.c"
    source.write_text(HARNESS.replace("/* SOLVE */", _solve_code()))
    program = tmp_path / "harness"
    subprocess.run(["cc", "-O3", "-Wall", "-Werror", *flags, "-I/usr/include/suitesparse",
                    "-o", str(program), str(source), "-lklu"], check=True)
    if flags and "avx2" not in Path("/proc/cpuinfo").read_text():
        pytest.skip("built for AVX2, which this processor lacks")
    run = subprocess.run([str(program)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "differ" not in run.stdout and run.stdout.count("blocks") == 2, run.stdout
