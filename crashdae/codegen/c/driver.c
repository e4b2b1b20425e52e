/* crashdae's driver for an exported model (see driver.h).
 *
 * Adaptive: SUNDIALS IDAS, BDF of variable order, the iteration matrix
 * dF/dy + cj dF/dy' from the generated cd_jacobian (compressed sparse
 * columns, filled straight into SUNDIALS' sparse matrix) factored by KLU;
 * events by IDA's root finding (decreasing crossings, each event once, the
 * first terminal one in index order ends the run: crashdae/solve/events.py);
 * outputs on the output grid by cubic Hermite interpolation of (y, y') between
 * IDA's steps (as crashdae/solve/ida.py).  With a
 * cd_sensitivity, IDAS also integrates the forward sensitivities (staggered
 * corrector on the same factored iteration matrix) and stores them on the points
 * where the full state is kept.
 *
 * Fixed step: BDF2 from the linear predictor, NEWTON_ITERS Newton iterations
 * on the generated cd_bdf2_system solved by KLU; a chunk of CHUNK steps in
 * which any step's cd_bdf2_check norm exceeds NEWTON_TOL is redone with
 * NEWTON_ITERS_MAX.  The same rule as the Python fixed-step backend
 * (crashdae/solve/fixed.py); event times are the root of the cubic through
 * the steps around the crossing, as crashdae/solve/events.py.
 *
 * Set-up: every allocation and SUNDIALS constructor is checked (a failure ends
 * the run through setup_jump with status 3 and its cause), and every SUNDIALS
 * set-up call's flag (SETUP: a negative one ends the run naming the call).
 *
 * Initial values: x0 from cd_x0, z0 by Newton on g(t0, x0, z, p) = 0 from
 * cd_z_guess (KLU on dg/dz), y'0 = [f(t0, x0, z0); 0] from the residual; IDA then refines
 * z0 and y'0 with IDACalcIC (IDA_YA_YDP_INIT), as the Python `ida` backend.
 */
#include <math.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <idas/idas.h>
#include <nvector/nvector_serial.h>
#include <sunlinsol/sunlinsol_klu.h>
#include <sundials/sundials_nonlinearsolver.h>
#include <sunnonlinsol/sunnonlinsol_newton.h>
#include <sunmatrix/sunmatrix_sparse.h>

#include "crashdae_model.h"
#include "driver.h"

/* the same limits and rules as crashdae/solve/ida.py and fixed.py */
#define IC_ABSTOL 1e-12
#define IC_MAX_ITER 100
#define IC_RESIDUAL_OK 1e-8
#define NEWTON_ITERS 2
#define NEWTON_ITERS_MAX 3
#define NEWTON_TOL 1e-4
#define CHUNK 500

/* ---- set-up failures ------------------------------------------------------------
 * A NULL from an allocation or a SUNDIALS constructor ends the run at once, through
 * the jump the entry point set: status 3 and the cause.  What was allocated before
 * it is not freed (the process is short of memory). */
static _Thread_local jmp_buf *setup_jump;
static _Thread_local char setup_cause[160];

static void *need(void *v, const char *what) {
  if (v) return v;
  snprintf(setup_cause, sizeof setup_cause, "%s failed (out of memory)", what);
  if (setup_jump) longjmp(*setup_jump, 1);
  fprintf(stderr, "error: %s\n", setup_cause);
  exit(3);
}

static void *alloc(size_t n, size_t size) {
  return need(calloc(n > 0 ? n : 1, size), "memory allocation");
}

/* ---- calling a generated Function ------------------------------------------- */
typedef struct {
  cd_eval_fn eval;
  const double **arg; double **res; cd_int *iw; double *w;
} fun;

static void fun_init(fun *f, cd_eval_fn eval, cd_work_fn work) {
  cd_int na, nr, niw, nw;
  work(&na, &nr, &niw, &nw);
  f->eval = eval;
  f->arg = alloc(na, sizeof(double *));
  f->res = alloc(nr, sizeof(double *));
  f->iw = alloc(niw, sizeof(cd_int));
  f->w = alloc(nw, sizeof(double));
}

static void fun_free(fun *f) { free(f->arg); free(f->res); free(f->iw); free(f->w); }

static int fun_call(fun *f, const double **in, int n_in, double **out, int n_out) {
  for (int i = 0; i < n_in; i++) f->arg[i] = in[i];
  for (int i = 0; i < n_out; i++) f->res[i] = out[i];
  return f->eval(f->arg, f->res, f->iw, f->w, 0);
}

/* compressed-column pattern [nrow, ncol, colind..., row...]; dense ones are [nrow, ncol, 1] */
static int is_dense(const cd_int *sp) { return sp[1] > 0 && sp[2] == 1; }

static long pattern_nnz(const cd_int *sp) { return is_dense(sp) ? sp[0] * sp[1] : sp[2 + sp[1]]; }

/* a SUNDIALS CSC matrix with the pattern of a generated Function's output */
static SUNMatrix csc_matrix(const cd_int *sp, SUNContext ctx) {
  long n = sp[1], nnz = pattern_nnz(sp);
  SUNMatrix A = need(SUNSparseMatrix(sp[0], n, nnz, CSC_MAT, ctx), "SUNSparseMatrix");
  sunindextype *colptr = SM_INDEXPTRS_S(A), *rowval = SM_INDEXVALS_S(A);
  if (is_dense(sp)) {
    for (long j = 0; j <= n; j++) colptr[j] = j * sp[0];
    for (long k = 0; k < nnz; k++) rowval[k] = k % sp[0];
  } else {
    for (long j = 0; j <= n; j++) colptr[j] = sp[2 + j];
    for (long k = 0; k < nnz; k++) rowval[k] = sp[3 + n + k];
  }
  return A;
}

/* q = cd_derived(p): the model's parameter-only subexpressions, evaluated once */
static double *derived_parameters(const double *p) {
  fun d;
  fun_init(&d, cd_derived, cd_derived_work);
  double *q = alloc(cd_nq, sizeof(double));
  const double *in[1] = {p};
  fun_call(&d, in, 1, &q, 1);
  fun_free(&d);
  return q;
}

/* ---- growing arrays ------------------------------------------------------ */
typedef struct { double *v; long n, cap; int borrowed, overflow; } dbuf;

/* room for m values at the end of b, counted as written; NULL where b is the caller's
 * and full (checked after the run) */
static double *dbuf_reserve(dbuf *b, long m) {
  if (b->n + m > b->cap) {
    if (b->borrowed) { b->overflow = 1; return NULL; }
    b->cap = 2 * (b->n + m) + 1024;
    b->v = need(realloc(b->v, b->cap * sizeof(double)), "memory allocation");
  }
  b->n += m;
  return b->v + b->n - m;
}

static void dbuf_push(dbuf *b, const double *x, long m) {
  double *at = dbuf_reserve(b, m);
  if (at) memcpy(at, x, m * sizeof(double));
}

/* a buffer of the caller's: written in place, never grown or freed */
static dbuf borrowed(double *v, long cap) { dbuf b = {v, 0, cap, 1, 0}; return b; }

static double now_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

/* the recorded outputs at LANES grid points at once (codegen/lanes.py, model_lanes*.c):
 * the points' times, their unknowns' rows and the rows their outputs go to */
int cd_outputs_lanes(const double *t, const double *const *y, const double *p,
                     const double *q, double *const *out, double *w);
extern const int cd_outputs_lanes_n;      /* LANES, or 0: record one point at a time */
extern const long cd_outputs_lanes_work;
typedef struct {
  int n, used;                            /* lanes, and points waiting in them */
  double *t, *y, *spare, *w;              /* n times, n rows of unknowns, n spare rows */
  const double **rows; double **outs;     /* the rows cd_outputs_lanes reads and writes */
} lanes;

/* ---- the run's shared state -------------------------------------------------- */
typedef struct {
  const double *p;
  double *q;                       /* derived parameters: cd_derived(p), once per run */
  const cd_options *opt;
  cd_result *res;
  int ny;
  fun residual, jacobian, outputs, events, bdf2_system, bdf2_check;
  long residual_evals, jacobian_evals;
  dbuf t, rec, t_keep, y_keep;
  int *armed, *seen;
  double *ev;                      /* event values at the current point */
  double *rec_now;                 /* recorded outputs at the current point */
  lanes lanes;                     /* grid points waiting for their outputs */
  int n_hits; int *hit_event; double *hit_t; int *hit_terminal;
  sunindextype *jac_colptr, *jac_rowval; long jac_nnz;    /* the iteration matrix's pattern */
  /* forward sensitivities (opt->sens) */
  const cd_sensitivity *sens;
  fun sens_b;
  double *jac0, *b;                /* dF/dy (pattern above) and dF/dp of the chosen parameters */
  double sens_t, *sens_y;          /* the point jac0 and b belong to (IDAS asks several times) */
  double *sens_work;               /* ny x ns: the sensitivity residual being summed */
  double partial_cj;               /* not NAN: ida_sens_residual gives exact_solve's
                                      right-hand side (partial_sens_residual) */
  double *s_at;                    /* ny x ns: the s that right-hand side was taken at */
  N_Vector *yS;                    /* work: sensitivities at an output point */
  SUNNonlinearSolver corrector;    /* the sensitivities' (exact_corrector) */
  SUNNonlinearSolver states_newton; /* the states' (IDAS's Newton, states_newton_solve) */
  double converged_at;             /* t where it converged last: IDAS's next residual
                                      there is asked for nothing (states_newton_solve) */
  dbuf s_keep;
  long sens_residual_evals;
} run;

static void record(run *r, double t, const double *y, int keep) {
  double *out = r->rec_now;
  const double *in[5] = {&t, y, y + cd_nx, r->p, r->q};
  fun_call(&r->outputs, in, 5, &out, 1);
  dbuf_push(&r->t, &t, 1);
  dbuf_push(&r->rec, out, cd_nrec);
  if (keep) {
    dbuf_push(&r->t_keep, &t, 1);
    dbuf_push(&r->y_keep, y, r->ny);
  }
}

/* the waiting grid points' outputs, written where record() puts them; the lanes past
 * the last point repeat the first, into spare rows */
static void flush_lanes(run *r) {
  lanes *L = &r->lanes;
  if (!L->used) return;
  double *at = dbuf_reserve(&r->rec, (long)L->used * cd_nrec);
  for (int l = 0; l < L->n; l++) {
    int waiting = l < L->used;
    if (!waiting) L->t[l] = L->t[0];
    L->rows[l] = L->y + (long)(waiting ? l : 0) * r->ny;
    L->outs[l] = (waiting && at ? at : L->spare) + (long)l * cd_nrec;
  }
  cd_outputs_lanes(L->t, L->rows, r->p, r->q, L->outs, L->w);
  dbuf_push(&r->t, L->t, L->used);
  L->used = 0;
}

/* where the next grid point's unknowns go: the next lane's row, or y without lanes */
static double *grid_row(run *r, double *y) {
  return r->lanes.n ? r->lanes.y + (long)r->lanes.used * r->ny : y;
}

/* a grid point inside a step: as record(), its outputs evaluated with the next
 * LANES - 1 points' (flush_lanes before anything else is recorded); the kept
 * unknowns, a buffer of their own, are kept at once */
static void record_grid(run *r, double t, const double *y, int keep) {
  lanes *L = &r->lanes;
  if (!L->n) {
    record(r, t, y, keep);
    return;
  }
  L->t[L->used] = t;
  double *row = grid_row(r, NULL);
  if (row != y) memcpy(row, y, r->ny * sizeof(double));
  if (keep) {
    dbuf_push(&r->t_keep, &t, 1);
    dbuf_push(&r->y_keep, y, r->ny);
  }
  if (++L->used == L->n) flush_lanes(r);
}

static void lanes_init(run *r) {
  lanes *L = &r->lanes;
  memset(L, 0, sizeof *L);
  L->n = cd_outputs_lanes_n;
  if (!L->n) return;
  L->t = alloc(L->n, sizeof(double));
  L->y = alloc((long)L->n * r->ny, sizeof(double));
  L->spare = alloc((long)L->n * (cd_nrec ? cd_nrec : 1), sizeof(double));
  L->w = alloc(cd_outputs_lanes_work, sizeof(double));
  L->rows = alloc(L->n, sizeof(double *));
  L->outs = alloc(L->n, sizeof(double *));
}

static void lanes_free(lanes *L) {
  free(L->t); free(L->y); free(L->spare); free(L->w); free(L->rows); free(L->outs);
}

static void evaluate_events(run *r, double t, const double *y, double *ev) {
  const double *in[5] = {&t, y, y + cd_nx, r->p, r->q};
  if (cd_nev) fun_call(&r->events, in, 5, &ev, 1);
}

static void add_hit(run *r, int i, double t) {
  r->seen[i] = 1;
  r->hit_event[r->n_hits] = i;
  r->hit_t[r->n_hits] = t;
  r->hit_terminal[r->n_hits] = r->opt->terminal[i];
  r->n_hits++;
}

static int is_terminal(run *r, int i) {
  return r->opt->terminal[i];
}

static void fail(run *r, const char *cause, double t_fail, double t_state, const double *y) {
  r->res->status = 3;
  r->res->t_fail = t_fail;
  r->res->t_state = t_state;
  if (y) memcpy(r->res->y_state, y, r->ny * sizeof(double));
  snprintf(r->res->message, sizeof r->res->message, "%s", cause);
}

/* a SUNDIALS set-up call's flag: a negative one fails the run naming the call */
static int setup_flag(run *r, int flag, const char *call) {
  if (flag >= 0) return 0;
  char msg[200];
  snprintf(msg, sizeof msg, "SUNDIALS set-up %.*s returned %d (%s)", (int)strcspn(call, "("),
           call, flag, IDAGetReturnFlagName(flag));
  fail(r, msg, r->opt->t0, r->opt->t0, NULL);
  return 3;
}
#define SETUP(call) do { if (!status) status = setup_flag(r, (call), #call); } while (0)

/* ---- consistent initial values: Newton on g(t0, x0, z, p) = 0 -------------- */
static int initial_values(run *r, SUNContext ctx, double *y, double *yp) {
  int nx = cd_nx, nz = cd_nz;
  fun x0, zg, ic;
  fun_init(&x0, cd_x0, cd_x0_work);
  fun_init(&zg, cd_z_guess, cd_z_guess_work);
  const double *pin[1] = {r->p};
  double *xo = y, *zo = y + nx;
  fun_call(&x0, pin, 1, &xo, 1);
  fun_call(&zg, pin, 1, &zo, 1);
  fun_free(&x0); fun_free(&zg);
  int ok = 1;
  if (nz > 0) {
    fun_init(&ic, cd_ic_system, cd_ic_system_work);
    SUNMatrix A = csc_matrix(cd_ic_system_sparsity_out(1), ctx);
    N_Vector b = need(N_VNew_Serial(nz, ctx), "N_VNew_Serial");
    N_Vector dz = need(N_VNew_Serial(nz, ctx), "N_VNew_Serial");
    SUNLinearSolver LS = need(SUNLinSol_KLU(b, A, ctx), "SUNLinSol_KLU");
    int status = 0;
    SETUP(SUNLinSolInitialize(LS));
    double t0 = r->opt->t0, gmax = INFINITY;
    for (int it = 0; it <= IC_MAX_ITER && !status; it++) {
      const double *in[5] = {zo, &t0, y, r->p, r->q};
      double *out[2] = {N_VGetArrayPointer(b), SM_DATA_S(A)};
      fun_call(&ic, in, 5, out, 2);
      gmax = 0;
      for (int i = 0; i < nz; i++) gmax = fmax(gmax, fabs(out[0][i]));
      if (gmax <= IC_ABSTOL || it == IC_MAX_ITER) break;
      if (SUNLinSolSetup(LS, A) || SUNLinSolSolve(LS, A, dz, b, 0.0)) { gmax = INFINITY; break; }
      double step = 0, *d = N_VGetArrayPointer(dz);
      for (int i = 0; i < nz; i++) { zo[i] -= d[i]; step = fmax(step, fabs(d[i])); }
      if (step <= IC_ABSTOL) {           /* converged in the step: final residual below */
        const double *in2[5] = {zo, &t0, y, r->p, r->q};
        fun_call(&ic, in2, 5, out, 2);
        gmax = 0;
        for (int i = 0; i < nz; i++) gmax = fmax(gmax, fabs(out[0][i]));
        break;
      }
    }
    SUNLinSolFree(LS); SUNMatDestroy(A); N_VDestroy(b); N_VDestroy(dz); fun_free(&ic);
    if (status) return 0;
    if (!(gmax <= IC_RESIDUAL_OK)) {
      char msg[160];
      snprintf(msg, sizeof msg, "consistent initial values not found: max |g| = %.3g", gmax);
      fail(r, msg, r->opt->t0, r->opt->t0, y);
      ok = 0;
    }
  }
  /* x'0 = f(t0, x0, z0): the residual [x' - f; g] at y' = 0 is [-f; g] */
  double t0 = r->opt->t0, *res0 = alloc(nx + nz, sizeof(double));
  for (int i = 0; i < nx + nz; i++) yp[i] = 0.0;
  const double *in[5] = {&t0, y, yp, r->p, r->q};
  fun_call(&r->residual, in, 5, &res0, 1);
  for (int i = 0; i < nx; i++) yp[i] = -res0[i];
  free(res0);
  return ok;
}

/* ---- faster serial vector kernels for IDA's hottest operations ------------------ */
/* WIDE_LOOPS: the element-wise loops marked so are built twice where the compiler can
 * (GCC's and clang's function multiversioning; x86-64 with glibc's ifunc), with AVX2
 * (4 doubles an instruction) and for the baseline (SSE2, 2), the one the processor runs
 * picked at load time.  The same operations per element in either, and AVX2 alone brings
 * no fused multiply-add, so the values are the same bit for bit. */
#ifndef WIDE_LOOPS                                /* -DWIDE_LOOPS= builds the baseline alone */
#if defined(__x86_64__) && defined(__GLIBC__) && !defined(__TINYC__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define WIDE_LOOPS __attribute__((target_clones("avx2", "default")))
#endif
#endif
#endif
#ifndef WIDE_LOOPS
#define WIDE_LOOPS
#endif

/* z = sum_j c[j] X[j]: IDA's predictor and step completion */
WIDE_LOOPS static int fast_linear_combination(int nvec, realtype *c, N_Vector *X, N_Vector z) {
  sunindextype n = NV_LENGTH_S(z);
  double *zd = NV_DATA_S(z);            /* may be X[0] */
  const double *x0 = NV_DATA_S(X[0]);
  if (nvec == 1) { for (sunindextype i = 0; i < n; i++) zd[i] = c[0] * x0[i]; return 0; }
  const double *x1 = NV_DATA_S(X[1]);
  if (X[0] == z) {
    for (sunindextype i = 0; i < n; i++) zd[i] = c[0] * zd[i] + c[1] * x1[i];
  } else {
    for (sunindextype i = 0; i < n; i++) zd[i] = c[0] * x0[i] + c[1] * x1[i];
  }
  for (int j = 2; j < nvec; j++) {
    const double *xj = NV_DATA_S(X[j]);
    double cj = c[j];
    for (sunindextype i = 0; i < n; i++) zd[i] += cj * xj[i];
  }
  return 0;
}

/* sum_i (x_i w_i)^2: IDA's weighted RMS norms */
static realtype fast_wsqrsum(N_Vector x, N_Vector w) {
  sunindextype n = NV_LENGTH_S(x);
  const double *restrict xd = NV_DATA_S(x), *restrict wd = NV_DATA_S(w);
  double s = 0;
  for (sunindextype i = 0; i < n; i++) { double v = xd[i] * wd[i]; s += v * v; }
  return s;
}

static realtype fast_wrmsnorm(N_Vector x, N_Vector w) {
  return sqrt(fast_wsqrsum(x, w) / NV_LENGTH_S(x));
}

/* Z[j] = sum_i c[i] X[i][j] for each of nvec vectors: IDAS's sensitivity predictor and
 * step completion (Z may be X[0]) */
static int fast_linear_combination_array(int nvec, int nsum, realtype *c, N_Vector **X,
                                         N_Vector *Z) {
  for (int j = 0; j < nvec; j++) {
    N_Vector col[16];
    if (nsum > 16) return N_VLinearCombinationVectorArray_Serial(nvec, nsum, c, X, Z);
    for (int i = 0; i < nsum; i++) col[i] = X[i][j];
    fast_linear_combination(nsum, c, col, Z[j]);
  }
  return 0;
}

/* SUNDIALS' serial vector kernels as Debian builds them run unoptimised (-O0: every
 * operand loaded from and stored to the stack), and IDAS's own vector work was a third
 * of a sensitivity run's instructions.  The operations below compute what
 * nvector_serial.c computes, case by case (special values of the coefficients take
 * fewer operations there, and so round differently), compiled with the driver. */

/* z = a x + b y (z may be x or y) */
WIDE_LOOPS static void linear_sum(sunindextype n, double a, const double *x, double b,
                                  const double *y, double *z) {
  sunindextype i;
  if (a == 1.0 && b == 1.0)        for (i = 0; i < n; i++) z[i] = x[i] + y[i];
  else if (a == 1.0 && b == -1.0)  for (i = 0; i < n; i++) z[i] = x[i] - y[i];
  else if (a == -1.0 && b == 1.0)  for (i = 0; i < n; i++) z[i] = y[i] - x[i];
  else if (a == 1.0)               for (i = 0; i < n; i++) z[i] = b * y[i] + x[i];
  else if (b == 1.0)               for (i = 0; i < n; i++) z[i] = a * x[i] + y[i];
  else if (a == -1.0)              for (i = 0; i < n; i++) z[i] = b * y[i] - x[i];
  else if (b == -1.0)              for (i = 0; i < n; i++) z[i] = a * x[i] - y[i];
  else if (a == b)                 for (i = 0; i < n; i++) z[i] = a * (x[i] + y[i]);
  else if (a == -b)                for (i = 0; i < n; i++) z[i] = a * (x[i] - y[i]);
  else                             for (i = 0; i < n; i++) z[i] = a * x[i] + b * y[i];
}

static void fast_linear_sum(realtype a, N_Vector x, realtype b, N_Vector y, N_Vector z) {
  linear_sum(NV_LENGTH_S(z), a, NV_DATA_S(x), b, NV_DATA_S(y), NV_DATA_S(z));
}

static int fast_linear_sum_array(int nvec, realtype a, N_Vector *X, realtype b, N_Vector *Y,
                                 N_Vector *Z) {
  for (int j = 0; j < nvec; j++)
    linear_sum(NV_LENGTH_S(Z[j]), a, NV_DATA_S(X[j]), b, NV_DATA_S(Y[j]), NV_DATA_S(Z[j]));
  return 0;
}

/* z = c x: 1 x and -1 x are x and -x exactly, the copy and negation nvector_serial.c makes */
WIDE_LOOPS static void scale(sunindextype n, double c, const double *x, double *z) {
  if (c == 1.0) { if (z != x) memmove(z, x, n * sizeof(double)); return; }
  for (sunindextype i = 0; i < n; i++) z[i] = c * x[i];
}

static void fast_scale(realtype c, N_Vector x, N_Vector z) {
  scale(NV_LENGTH_S(z), c, NV_DATA_S(x), NV_DATA_S(z));
}

static int fast_scale_array(int nvec, realtype *c, N_Vector *X, N_Vector *Z) {
  for (int j = 0; j < nvec; j++) scale(NV_LENGTH_S(Z[j]), c[j], NV_DATA_S(X[j]), NV_DATA_S(Z[j]));
  return 0;
}

WIDE_LOOPS static void fast_const(realtype c, N_Vector z) {
  double *zd = NV_DATA_S(z);
  for (sunindextype i = 0, n = NV_LENGTH_S(z); i < n; i++) zd[i] = c;
}

WIDE_LOOPS static void fast_abs(N_Vector x, N_Vector z) {
  const double *xd = NV_DATA_S(x);
  double *zd = NV_DATA_S(z);
  for (sunindextype i = 0, n = NV_LENGTH_S(z); i < n; i++) zd[i] = fabs(xd[i]);
}

WIDE_LOOPS static void fast_inv(N_Vector x, N_Vector z) {
  const double *xd = NV_DATA_S(x);
  double *zd = NV_DATA_S(z);
  for (sunindextype i = 0, n = NV_LENGTH_S(z); i < n; i++) zd[i] = 1.0 / xd[i];
}

static void fast_vector_ops(N_Vector v) {
  N_VEnableFusedOps_Serial(v, SUNTRUE);
  v->ops->nvlinearcombination = fast_linear_combination;
  v->ops->nvlinearcombinationvectorarray = fast_linear_combination_array;
  v->ops->nvwsqrsumlocal = fast_wsqrsum;
  v->ops->nvwrmsnorm = fast_wrmsnorm;
  v->ops->nvlinearsum = fast_linear_sum;
  v->ops->nvlinearsumvectorarray = fast_linear_sum_array;
  v->ops->nvscale = fast_scale;
  v->ops->nvscalevectorarray = fast_scale_array;
  v->ops->nvconst = fast_const;
  v->ops->nvabs = fast_abs;
  v->ops->nvinv = fast_inv;
}

/* SUNMatZero for the iteration matrix: nothing to do.  IDAS zeroes the matrix only
 * in idaLsSetup, right before ida_jacobian, which writes every entry of the pattern
 * (a generated Function writes all its output's nonzeros); the pattern, set once by
 * csc_matrix, is never changed (KLU reads it). */
static int skip_matrix_zero(SUNMatrix A) {
  (void)A;
  return 0;
}

/* ---- IDA callbacks -------------------------------------------------------------- */
static int ida_residual(realtype t, N_Vector yy, N_Vector yp, N_Vector rr, void *data) {
  run *r = data;
  double *out = N_VGetArrayPointer(rr);
  const double *in[5] = {&t, N_VGetArrayPointer(yy), N_VGetArrayPointer(yp), r->p, r->q};
  if (t == r->converged_at) {              /* states_newton_solve: no reader */
    r->converged_at = NAN;
    return 0;
  }
  r->converged_at = NAN;
  r->residual_evals++;
  fun_call(&r->residual, in, 5, &out, 1);
  for (int i = 0; i < r->ny; i++)
    if (!isfinite(out[i])) return 1;        /* recoverable: IDA retries a shorter step */
  return 0;
}

static int ida_jacobian(realtype t, realtype cj, N_Vector yy, N_Vector yp, N_Vector rr,
                        SUNMatrix J, void *data, N_Vector t1, N_Vector t2, N_Vector t3) {
  run *r = data;
  double *out = SM_DATA_S(J);
  const double *in[6] = {&t, N_VGetArrayPointer(yy), N_VGetArrayPointer(yp), r->p, &cj, r->q};
  (void)rr; (void)t1; (void)t2; (void)t3;
  r->jacobian_evals++;
  return fun_call(&r->jacobian, in, 6, &out, 1);
}

static int ida_roots(realtype t, N_Vector yy, N_Vector yp, realtype *g, void *data) {
  run *r = data;
  (void)yp;
  evaluate_events(r, t, N_VGetArrayPointer(yy), g);
  /* an event fires once: after that its function is held at 1 for IDA, so that one
   * that hovers at zero (a bag at ambient pressure) cannot make IDA's root search
   * stop with "root found at and very near t" (IDA_ILL_INPUT) */
  for (int i = 0; i < cd_nev; i++)
    if (r->seen[i]) g[i] = 1.0;
  return 0;
}

/* dF/dy and dF/dp at (t, y, y'): evaluated once a point, since they depend on it alone
 * and the staggered corrector's iterations at one step share them */
static int sens_point_derivatives(run *r, realtype t, const double *y, const double *ypd) {
  int ny = r->ny;
  double zero = 0.0;
  if (t == r->sens_t && !memcmp(y, r->sens_y, ny * sizeof(double)) &&
      !memcmp(ypd, r->sens_y + ny, ny * sizeof(double)))
    return 0;
  const double *jin[6] = {&t, y, ypd, r->p, &zero, r->q};
  if (fun_call(&r->jacobian, jin, 6, &r->jac0, 1)) return -1;
  const double *bin[6] = {&t, y, ypd, r->p, r->q, r->sens->dq_dp};
  if (fun_call(&r->sens_b, bin, 6, &r->b, 1)) return -1;
  r->sens_t = t;
  memcpy(r->sens_y, y, ny * sizeof(double));
  memcpy(r->sens_y + ny, ypd, ny * sizeof(double));
  return 0;
}

/* the sensitivity residual less its part linear in s at the step's cj,
 * F_s - (dF/dy + cj dF/dy') s = dF/dp_j + [s_j' - cj s_j; 0]: exact_solve's right-hand side,
 * with no product by dF/dy (s is kept in r->s_at) */
WIDE_LOOPS static int partial_sens_residual(run *r, int ns, N_Vector *yS, N_Vector *ypS,
                                            N_Vector *rS) {
  int ny = r->ny, finite = 1;
  double cj = r->partial_cj;
  for (int j = 0; j < ns; j++) {
    const double *b = r->b + (long)j * ny, *s = N_VGetArrayPointer(yS[j]);
    const double *sp = N_VGetArrayPointer(ypS[j]);
    double *out = N_VGetArrayPointer(rS[j]);
    for (int i = 0; i < cd_nx; i++) out[i] = b[i] + (sp[i] - cj * s[i]);
    for (int i = cd_nx; i < ny; i++) out[i] = b[i];
    for (int i = 0; i < ny; i++) finite &= isfinite(out[i]) != 0;
    memcpy(r->s_at + (long)j * ny, s, ny * sizeof(double));
  }
  return finite ? 0 : 1;
}

/* dF/dy s_j + dF/dy' s_j' + dF/dp_j for each chosen parameter j (driver.h) */
static int ida_sens_residual(int ns, realtype t, N_Vector yy, N_Vector yp, N_Vector rr,
                             N_Vector *yS, N_Vector *ypS, N_Vector *rS, void *data,
                             N_Vector t1, N_Vector t2, N_Vector t3) {
  run *r = data;
  int ny = r->ny;
  const double *y = N_VGetArrayPointer(yy), *ypd = N_VGetArrayPointer(yp);
  (void)rr; (void)t1; (void)t2; (void)t3;
  r->sens_residual_evals++;
  if (sens_point_derivatives(r, t, y, ypd)) return -1;
  if (!isnan(r->partial_cj)) return partial_sens_residual(r, ns, yS, ypS, rS);
  /* out_j = dF/dp_j + [s_j'; 0] + dF/dy s_j: one pass over dF/dy's compressed columns
   * for all j (each nonzero read once, not once per parameter) */
  double *acc = r->sens_work, sc[ns];       /* row-major: a row's ns sums side by side */
  for (int j = 0; j < ns; j++) {
    const double *b = r->b + (long)j * ny, *sp = N_VGetArrayPointer(ypS[j]);
    for (int i = 0; i < cd_nx; i++) acc[(long)i * ns + j] = b[i] + sp[i];
    for (int i = cd_nx; i < ny; i++) acc[(long)i * ns + j] = b[i];
  }
  for (int col = 0; col < ny; col++) {
    int any = 0;
    for (int j = 0; j < ns; j++) any |= (sc[j] = NV_Ith_S(yS[j], col)) != 0.0;
    if (!any) continue;
    for (sunindextype k = r->jac_colptr[col]; k < r->jac_colptr[col + 1]; k++) {
      double v = r->jac0[k], *a = acc + (long)r->jac_rowval[k] * ns;
      for (int j = 0; j < ns; j++) a[j] += v * sc[j];
    }
  }
  int finite = 1;
  for (int j = 0; j < ns; j++) {
    double *out = N_VGetArrayPointer(rS[j]);
    for (int i = 0; i < ny; i++) finite &= isfinite(out[i] = acc[(long)i * ns + j]) != 0;
  }
  return finite ? 0 : 1;                      /* 1, recoverable: IDAS retries a shorter step */
}

/* ---- KLU's solve, several right-hand sides in the lanes of a vector -------------
 * klu_l_solve takes its right-hand sides four at a time and applies each entry of the
 * factors to the four in turn.  Here up to eight are the lanes of one vector (GCC's
 * vector extension: two AVX2 registers for eight), one multiply and one subtract an
 * entry.  For each right-hand side these are KLU's own operations in KLU's order (the
 * row permutation and scaling, the blocks from the last, L then U within a block, the
 * off-diagonal entries, the column permutation), and no multiply-add is fused, so the
 * result is klu_l_solve's bit for bit (tests/test_klu_lanes.py).  A lone right-hand
 * side left over goes to klu_l_solve itself. */
#if defined(__GNUC__) && !defined(__TINYC__)
#define LANE_SOLVE 1

/* column k of a block's L or U factor in KLU's storage: len indices, then len values */
#define FACTOR_COLUMN(LU, start, len, index, value)                                      \
  const SuiteSparse_long *index = (const SuiteSparse_long *)((LU) + (start));          \
  const double *value = (LU) + (start) +                                                 \
      ((len) * sizeof(SuiteSparse_long) + sizeof(double) - 1) / sizeof(double)

/* lane_solve<W>(S, N, nr, B, X): B[:, 0..nr-1] (leading dimension n, nr <= W) = A \ B by
 * KLU's factors, X the work of n vectors of W lanes */
#define LANE_SOLVE_OF_WIDTH(W)                                                            \
typedef double lanes##W __attribute__((vector_size(W * sizeof(double))));                \
                                                                                          \
WIDE_LOOPS static void block_solve##W(const klu_l_numeric *N, SuiteSparse_long k1,       \
                                      SuiteSparse_long k2, const double *LU, lanes##W *X) { \
  const double *Udiag = N->Udiag;                                                         \
  for (SuiteSparse_long k = k1; k < k2; k++) {              /* L, unit diagonal */        \
    SuiteSparse_long len = N->Llen[k];                                                    \
    FACTOR_COLUMN(LU, N->Lip[k], len, Li, Lx);                                            \
    lanes##W x = X[k];                                                                    \
    for (SuiteSparse_long p = 0; p < len; p++) X[k1 + Li[p]] -= Lx[p] * x;               \
  }                                                                                       \
  for (SuiteSparse_long k = k2 - 1; k >= k1; k--) {         /* U */                       \
    SuiteSparse_long len = N->Ulen[k];                                                    \
    FACTOR_COLUMN(LU, N->Uip[k], len, Ui, Ux);                                            \
    lanes##W x = X[k] / Udiag[k];                                                         \
    X[k] = x;                                                                             \
    for (SuiteSparse_long p = 0; p < len; p++) X[k1 + Ui[p]] -= Ux[p] * x;               \
  }                                                                                       \
}                                                                                         \
                                                                                          \
WIDE_LOOPS static void lane_solve##W(const klu_l_symbolic *S, const klu_l_numeric *N,    \
                                     int nr, double *B, void *work) {                    \
  SuiteSparse_long n = S->n;                                                              \
  const SuiteSparse_long *Pnum = N->Pnum, *Q = S->Q, *R = S->R, *Offp = N->Offp,         \
                         *Offi = N->Offi;                                                 \
  const double *Offx = N->Offx;                                                           \
  lanes##W *X = work;                                                                     \
  double *x = work;                                 /* X's lanes one by one */            \
  for (int j = 0; j < W; j++)                       /* the lanes past nr hold zeros */   \
    for (SuiteSparse_long k = 0; k < n; k++)                                              \
      x[k * W + j] = j < nr ? B[j * n + Pnum[k]] : 0.0;                                   \
  if (N->Rs) for (SuiteSparse_long k = 0; k < n; k++) X[k] = X[k] / N->Rs[k];             \
  for (SuiteSparse_long block = S->nblocks - 1; block >= 0; block--) {                   \
    SuiteSparse_long k1 = R[block], k2 = R[block + 1];                                    \
    if (k2 - k1 == 1) X[k1] = X[k1] / ((const double *)N->Udiag)[k1];                    \
    else block_solve##W(N, k1, k2, N->LUbx[block], X);                                    \
    if (block == 0) continue;                                                             \
    for (SuiteSparse_long k = k1; k < k2; k++) {            /* the off-diagonal blocks */ \
      lanes##W xk = X[k];                                                                 \
      for (SuiteSparse_long p = Offp[k]; p < Offp[k + 1]; p++) X[Offi[p]] -= Offx[p] * xk; \
    }                                                                                     \
  }                                                                                       \
  for (int j = 0; j < nr; j++)                                                            \
    for (SuiteSparse_long k = 0; k < n; k++) B[j * n + Q[k]] = x[k * W + j];              \
}
LANE_SOLVE_OF_WIDTH(4)
LANE_SOLVE_OF_WIDTH(8)
#endif

/* B (n x ns, column-major) = A \ B by KLU's factors, as klu_l_solve: nonzero if solved;
 * work: room for n vectors of 8 lanes, 64-byte aligned */
static int factors_solve(klu_l_symbolic *S, klu_l_numeric *N, int ns, double *B,
                         void *work, klu_l_common *common) {
  int j = 0;
#ifdef LANE_SOLVE
  for (int nr; (nr = ns - j) >= 2; j += nr) {
    if (nr > 4) lane_solve8(S, N, nr = nr < 8 ? nr : 8, B + (long)j * S->n, work);
    else lane_solve4(S, N, nr, B + (long)j * S->n, work);
  }
#else
  (void)work;
#endif
  return j >= ns || klu_l_solve(S, N, S->n, ns - j, B + (long)j * S->n, common);
}

/* ---- the sensitivities' corrector: one exact Newton step ------------------------
 * With the states of a step converged, IDAS's BDF discretisation of eq. (1) of
 * solve/forward.py, s' = s'_pred + cj (s - s_pred), is linear in the correction
 * c = s - s_pred:  (dF/dy + cj dF/dy') c = -(residual at c = 0), the matrix taken at the
 * converged state.  IDAS's own corrector iterates on it with the states' iteration matrix,
 * formed at an earlier state and cj, until its rate test passes (two iterations a step on a
 * crash, ten KLU solves for five parameters).  This corrector factors the matrix of the
 * step itself (dF/dy is the cj = 0 Jacobian ida_sens_residual evaluates anyway; dF/dy' is
 * the identity on the x rows) and solves for all parameters at once: the BDF
 * sensitivities, to rounding, in one iteration, with no rate to guess.  It solves for s
 * itself, (dF/dy + cj dF/dy') s = -(dF/dp + [s'_pred - cj s_pred; 0]), a right-hand side
 * with no product by dF/dy (partial_sens_residual), and returns c = s - s_pred. */
typedef struct { N_Vector *vecs; int nvecs; booleantype own_vecs; } senswrapper;  /* SUNDIALS 6's
                                   sensitivity wrapper vector (header not installed) */
typedef struct {
  run *r;
  SUNNonlinSolSysFn residual;      /* IDAS's: s = s_pred + c, s' = s'_pred + cj c, then (1) */
  N_Vector delta;                  /* a wrapper like the correction's */
  klu_l_symbolic *symbolic;
  klu_l_numeric *numeric;
  klu_l_common common;
  double *rhs;
  void *lanes;                     /* factors_solve's work: 8 right-hand sides at a time */
  int factor_scale;                /* KLU's row scaling for a new factorisation (its default) */
  sunindextype *x_diagonal;        /* where dF/dy' = 1 sits in the pattern */
  int iters, fails;                /* of the last solve: IDAS adds them up */
} exact_corrector;

/* the step's matrix factored (0) or not (1: singular).  It is formed in place of the
 * cj = 0 Jacobian, which this step needs for nothing else (the right-hand side has no
 * product by dF/dy); the point it belonged to is forgotten, so that a later call there
 * evaluates it again. */
static int exact_factor(exact_corrector *c, double cj) {
  run *r = c->r;
  double *matrix = r->jac0;
  for (int i = 0; i < cd_nx; i++) matrix[c->x_diagonal[i]] += cj;
  r->sens_t = NAN;
  SuiteSparse_long *colptr = (SuiteSparse_long *)r->jac_colptr;
  SuiteSparse_long *rowval = (SuiteSparse_long *)r->jac_rowval;
  /* a refactorisation keeps the factorisation's pivots, so the rows' scaling changes
     its rounding alone: it goes without (KLU then drops the scale; its pass over the
     matrix was 7% of a sensitivity run, docs/performance.md item 43), and a new
     factorisation pivots on the rows scaled, KLU's default */
  c->common.scale = -1;
  if (c->numeric && klu_l_refactor(colptr, rowval, matrix, c->symbolic, c->numeric,
                                   &c->common) && klu_l_rcond(c->symbolic, c->numeric, &c->common)
      && c->common.rcond > 3.7e-11)        /* SUNLinSol_KLU's limit, uround^(2/3) */
    return 0;
  if (c->numeric) klu_l_free_numeric(&c->numeric, &c->common);
  c->common.scale = c->factor_scale;
  c->numeric = klu_l_factor(colptr, rowval, matrix, c->symbolic, &c->common);
  return c->numeric == NULL;
}

WIDE_LOOPS static int exact_solve(SUNNonlinearSolver nls, N_Vector y0, N_Vector ycor,
                                  N_Vector w, realtype tol, booleantype setup, void *mem) {
  exact_corrector *c = nls->content;
  run *r = c->r;
  int ny = r->ny, ns = r->sens->ns;
  double cj;
  (void)y0; (void)w; (void)tol; (void)setup;
  c->iters = c->fails = 0;
  if (!c->delta && !(c->delta = N_VClone(ycor))) return SUN_NLS_MEM_FAIL;
  senswrapper *wrapper = c->delta->content;
  if (wrapper->nvecs != ns) return SUN_NLS_ILL_INPUT;  /* not SUNDIALS 6's wrapper */
  IDAGetCurrentCj(mem, &cj);
  r->partial_cj = cj;
  int flag = c->residual(ycor, c->delta, mem);  /* the right-hand side; sets r->jac0 here */
  r->partial_cj = NAN;
  if (flag) return flag;
  N_Vector *d = wrapper->vecs;
  for (int j = 0; j < ns; j++) {
    const double *dj = N_VGetArrayPointer(d[j]);
    for (int i = 0; i < ny; i++) c->rhs[(long)j * ny + i] = -dj[i];
  }
  if (exact_factor(c, cj) || !factors_solve(c->symbolic, c->numeric, ns, c->rhs, c->lanes,
                                           &c->common)) {
    c->fails = 1;
    return SUN_NLS_CONV_RECVR;                        /* singular: IDAS tries a shorter step */
  }
  for (int j = 0; j < ns; j++) {                     /* the correction: s - s at ycor */
    double *dj = N_VGetArrayPointer(d[j]);
    const double *s = c->rhs + (long)j * ny, *s_at = r->s_at + (long)j * ny;
    for (int i = 0; i < ny; i++) dj[i] = s[i] - s_at[i];
  }
  N_VLinearSum(1.0, ycor, 1.0, c->delta, ycor);
  c->iters = 1;
  return SUN_NLS_SUCCESS;
}

static SUNNonlinearSolver_Type exact_type(SUNNonlinearSolver nls) {
  (void)nls;
  return SUNNONLINEARSOLVER_ROOTFIND;
}
static int exact_set_residual(SUNNonlinearSolver nls, SUNNonlinSolSysFn fn) {
  ((exact_corrector *)nls->content)->residual = fn;
  return 0;
}
static int exact_num_iters(SUNNonlinearSolver nls, long *n) {
  *n = ((exact_corrector *)nls->content)->iters;
  return 0;
}
static int exact_cur_iter(SUNNonlinearSolver nls, int *n) {
  *n = ((exact_corrector *)nls->content)->iters;
  return 0;
}
static int exact_num_fails(SUNNonlinearSolver nls, long *n) {
  *n = ((exact_corrector *)nls->content)->fails;
  return 0;
}

static int exact_free(SUNNonlinearSolver nls) {
  if (!nls) return 0;
  exact_corrector *c = nls->content;
  if (c) {
    if (c->delta) N_VDestroy(c->delta);
    if (c->numeric) klu_l_free_numeric(&c->numeric, &c->common);
    if (c->symbolic) klu_l_free_symbolic(&c->symbolic, &c->common);
    free(c->rhs); free(c->lanes); free(c->x_diagonal); free(c);
  }
  SUNNonlinSolFreeEmpty(nls);
  return 0;
}

/* the corrector for run r, or NULL where dF/dy' = 1 has no place in the pattern */
static SUNNonlinearSolver exact_corrector_new(run *r, SUNContext ctx) {
  sunindextype *diagonal = alloc(cd_nx > 0 ? cd_nx : 1, sizeof(sunindextype));
  for (int i = 0; i < cd_nx; i++) {
    diagonal[i] = -1;
    for (sunindextype k = r->jac_colptr[i]; k < r->jac_colptr[i + 1]; k++)
      if (r->jac_rowval[k] == i) diagonal[i] = k;
    if (diagonal[i] < 0) { free(diagonal); return NULL; }
  }
  SUNNonlinearSolver nls = need(SUNNonlinSolNewEmpty(ctx), "SUNNonlinSolNewEmpty");
  exact_corrector *c = alloc(1, sizeof(exact_corrector));
  memset(c, 0, sizeof *c);
  c->r = r;
  c->x_diagonal = diagonal;
  c->rhs = alloc((long)r->ny * r->sens->ns, sizeof(double));
  c->lanes = need(aligned_alloc(64, (size_t)(r->ny > 0 ? r->ny : 1) * 8 * sizeof(double)),
                  "memory allocation");
  klu_l_defaults(&c->common);
  c->factor_scale = c->common.scale;
  c->symbolic = need(klu_l_analyze(r->ny, (SuiteSparse_long *)r->jac_colptr,
                                   (SuiteSparse_long *)r->jac_rowval, &c->common), "klu_l_analyze");
  nls->content = c;
  nls->ops->gettype = exact_type;
  nls->ops->solve = exact_solve;
  nls->ops->free = exact_free;
  nls->ops->setsysfn = exact_set_residual;
  nls->ops->getnumiters = exact_num_iters;
  nls->ops->getcuriter = exact_cur_iter;
  nls->ops->getnumconvfails = exact_num_fails;
  return nls;
}

/* IDAS's sensitivities at time t (within the last step) onto the kept points */
static int keep_sensitivities(run *r, void *mem, double t) {
  if (!r->sens) return 0;
  int flag = IDAGetSensDky(mem, t, 0, r->yS);
  for (int j = 0; j < r->sens->ns; j++) dbuf_push(&r->s_keep, N_VGetArrayPointer(r->yS[j]), r->ny);
  return flag;
}

/* s_z(t0) and s'(t0) consistent with s_x(t0) = dx0/dp (solve/forward.py, eq. (2)):
 * the g rows of dF/dy s + dF/dp at s_z = 0 are dg/dx s_x + dg/dp, so
 * dg/dz s_z = -(those); then s_x' = -(x rows of dF/dy s + dF/dp), s_z' = 0 */
static int consistent_sensitivities(run *r, SUNContext ctx, N_Vector yy, N_Vector yp,
                                    N_Vector *s0, N_Vector *sp0, N_Vector *rS) {
  int ns = r->sens->ns, nx = cd_nx, nz = cd_nz, flag = 0;
  double t0 = r->opt->t0;
  for (int j = 0; j < ns; j++) {
    N_VConst(0.0, sp0[j]);
    for (int i = nx; i < nx + nz; i++) NV_Ith_S(s0[j], i) = 0.0;
  }
  if (ida_sens_residual(ns, t0, yy, yp, NULL, s0, sp0, rS, r, NULL, NULL, NULL)) return 1;
  if (nz > 0) {
    fun ic;
    fun_init(&ic, cd_ic_system, cd_ic_system_work);
    SUNMatrix A = csc_matrix(cd_ic_system_sparsity_out(1), ctx);
    N_Vector b = need(N_VNew_Serial(nz, ctx), "N_VNew_Serial");
    N_Vector dz = need(N_VNew_Serial(nz, ctx), "N_VNew_Serial");
    double *y = N_VGetArrayPointer(yy);
    const double *in[5] = {y + nx, &t0, y, r->p, r->q};
    double *out[2] = {N_VGetArrayPointer(b), SM_DATA_S(A)};
    fun_call(&ic, in, 5, out, 2);                  /* dg/dz at (t0, x0, z0) */
    SUNLinearSolver LS = need(SUNLinSol_KLU(b, A, ctx), "SUNLinSol_KLU");
    flag = SUNLinSolInitialize(LS) || SUNLinSolSetup(LS, A);
    for (int j = 0; j < ns && !flag; j++) {
      memcpy(N_VGetArrayPointer(b), N_VGetArrayPointer(rS[j]) + nx, nz * sizeof(double));
      flag = SUNLinSolSolve(LS, A, dz, b, 0.0);
      for (int i = 0; i < nz; i++) NV_Ith_S(s0[j], nx + i) = -NV_Ith_S(dz, i);
    }
    SUNLinSolFree(LS); SUNMatDestroy(A); N_VDestroy(b); N_VDestroy(dz); fun_free(&ic);
    if (flag) return 1;
    if (ida_sens_residual(ns, t0, yy, yp, NULL, s0, sp0, rS, r, NULL, NULL, NULL)) return 1;
  }
  for (int j = 0; j < ns; j++)
    for (int i = 0; i < nx; i++) NV_Ith_S(sp0[j], i) = -NV_Ith_S(rS[j], i);
  return 0;
}

/* ---- the states' Newton iteration, as IDAS's own, telling where it converged -----
 * With staggered sensitivities, IDAStep (idas.c) evaluates the residual once more at
 * the converged state of every step whose error test passed, "needed for future
 * evaluations of sens. RHS": it hands that residual to ida_sens_residual, which reads
 * none (its rr), and nothing else reads it before the next Newton iteration writes it
 * again.  So ida_residual returns at once when next asked at the t where this solve has
 * just converged: one residual a step less (the sensitivities of test 1's 5 bag parameters:
 * 1,560 of 3,917), the same values.  A step tried again (a failed error test) solves anew, from no
 * converged t, even where the stop time gives it the same t. */
static int states_newton_solve(SUNNonlinearSolver nls, N_Vector y0, N_Vector ycor,
                               N_Vector w, realtype tol, booleantype setup, void *mem) {
  void *data = NULL;
  realtype t;
  if (IDAGetUserData(mem, &data) || IDAGetCurrentTime(mem, &t)) return SUN_NLS_MEM_NULL;
  run *r = data;
  r->converged_at = NAN;
  int flag = SUNNonlinSolSolve_Newton(nls, y0, ycor, w, tol, setup, mem);
  if (flag == SUN_NLS_SUCCESS) r->converged_at = t;
  return flag;
}

/* IDAS's default states' solver (IDAInit: SUNNonlinSol_Newton on yy, set by
 * IDASetNonlinearSolver, which gives it IDAS's test and iteration limit), made here so that
 * its solve can be states_newton_solve */
static int set_states_newton(run *r, void *mem, SUNContext ctx, N_Vector yy) {
  r->states_newton = need(SUNNonlinSol_Newton(yy, ctx), "SUNNonlinSol_Newton");
  r->states_newton->ops->solve = states_newton_solve;
  return IDASetNonlinearSolver(mem, r->states_newton);
}

static int init_sensitivities(run *r, void *mem, SUNContext ctx, N_Vector yy, N_Vector yp) {
  const cd_sensitivity *S = r->sens;
  int ny = r->ny, ns = S->ns;
  N_Vector *s0 = need(N_VCloneVectorArray(ns, yy), "N_VCloneVectorArray");
  N_Vector *sp0 = need(N_VCloneVectorArray(ns, yy), "N_VCloneVectorArray");
  N_Vector *rS = need(N_VCloneVectorArray(ns, yy), "N_VCloneVectorArray");
  for (int j = 0; j < ns; j++)
    memcpy(N_VGetArrayPointer(s0[j]), S->s0 + (long)j * ny, ny * sizeof(double));
  r->yS = need(N_VCloneVectorArray(ns, yy), "N_VCloneVectorArray");
  r->jac0 = alloc(r->jac_nnz, sizeof(double));
  r->b = alloc((long)ny * ns, sizeof(double));
  r->sens_y = alloc(2 * ny, sizeof(double));
  r->sens_work = alloc((long)ny * ns, sizeof(double));
  r->s_at = alloc((long)ny * ns, sizeof(double));
  r->sens_t = NAN;
  r->partial_cj = NAN;
  fun_init(&r->sens_b, S->b, S->b_work);
  int flag = consistent_sensitivities(r, ctx, yy, yp, s0, sp0, rS) ? IDA_ILL_INPUT : 0;
  if (!flag) flag = set_states_newton(r, mem, ctx, yy);
  if (!flag) flag = IDASensInit(mem, ns, IDA_STAGGERED, ida_sens_residual, s0, sp0);
  if (!S->idas_corrector) r->corrector = exact_corrector_new(r, ctx);
  if (!flag && r->corrector) flag = IDASetNonlinearSolverSensStg(mem, r->corrector);
  if (!flag) flag = IDASetSensParams(mem, NULL, (realtype *)S->pbar, NULL);
  if (!flag) flag = IDASensEEtolerances(mem);
  if (!flag) flag = IDASetSensErrCon(mem, S->error_control ? SUNTRUE : SUNFALSE);
  N_VDestroyVectorArray(s0, ns);
  N_VDestroyVectorArray(sp0, ns);
  N_VDestroyVectorArray(rS, ns);
  return flag;
}

/* y(t_last + s h) on the cubic Hermite interpolant of (y, y') at a step's two ends */
WIDE_LOOPS static void hermite(int ny, double s, double h, const double *y_a, const double *yp_a,
                               const double *y_b, const double *yp_b, double *y) {
  double s2 = s * s, s3 = s2 * s;
  double h00 = 2 * s3 - 3 * s2 + 1, h10 = (s3 - 2 * s2 + s) * h;
  double h01 = -2 * s3 + 3 * s2, h11 = (s3 - s2) * h;
  for (int i = 0; i < ny; i++) y[i] = h00 * y_a[i] + h10 * yp_a[i] + h01 * y_b[i] + h11 * yp_b[i];
}

/* the output grid: t0 + k step, k = 0..n, cut before the end, then the end (as ida.py) */
static double grid_time(const cd_options *o, long k) { return o->t0 + o->output_step * (double)k; }

static int solve_ida(run *r, SUNContext ctx, double *y0, double *yp0) {
  const cd_options *o = r->opt;
  int ny = r->ny, status = 0;
  N_Vector yy = need(N_VMake_Serial(ny, y0, ctx), "N_VMake_Serial");
  N_Vector yp = need(N_VMake_Serial(ny, yp0, ctx), "N_VMake_Serial");
  /* IDA clones its work vectors from yy: with the fused operations enabled its
   * linear combinations are one loop each, not a chain of N_VLinearSum calls
   * (those were 18% of a crash run's instructions) */
  fast_vector_ops(yy);
  fast_vector_ops(yp);
  N_Vector atol = need(N_VNew_Serial(ny, ctx), "N_VNew_Serial");
  N_Vector id = need(N_VNew_Serial(ny, ctx), "N_VNew_Serial");
  for (int i = 0; i < ny; i++) {
    NV_Ith_S(atol, i) = o->atol * cd_unknown_scales[i];
    NV_Ith_S(id, i) = i < cd_nx ? 1.0 : 0.0;
  }
  void *mem = need(IDACreate(ctx), "IDACreate");
  SETUP(IDAInit(mem, ida_residual, o->t0, yy, yp));
  int ida_ready = !status;                /* IDA's counters exist */
  SETUP(IDASVtolerances(mem, o->rtol, atol));
  SETUP(IDASetUserData(mem, r));
  SETUP(IDASetId(mem, id));
  SETUP(IDASetMaxNumSteps(mem, o->max_steps));
  SETUP(IDASetStopTime(mem, o->t_end));
  if (o->max_step > 0) SETUP(IDASetMaxStep(mem, o->max_step));
  SUNMatrix A = csc_matrix(cd_jacobian_sparsity_out(0), ctx);
  A->ops->zero = skip_matrix_zero;
  r->jac_nnz = SM_NNZ_S(A);
  r->jac_colptr = alloc(ny + 1, sizeof(sunindextype));
  r->jac_rowval = alloc(r->jac_nnz, sizeof(sunindextype));
  memcpy(r->jac_colptr, SM_INDEXPTRS_S(A), (ny + 1) * sizeof(sunindextype));
  memcpy(r->jac_rowval, SM_INDEXVALS_S(A), r->jac_nnz * sizeof(sunindextype));
  SUNLinearSolver LS = need(SUNLinSol_KLU(yy, A, ctx), "SUNLinSol_KLU");
  SETUP(IDASetLinearSolver(mem, LS, A));
  SETUP(IDASetJacFn(mem, ida_jacobian));
  if (r->sens) SETUP(init_sensitivities(r, mem, ctx, yy, yp));
  int sens_ready = r->sens && !status;
  int *dirs = alloc(cd_nev, sizeof(int)), *found = alloc(cd_nev, sizeof(int));
  if (cd_nev) {
    for (int i = 0; i < cd_nev; i++) dirs[i] = -1;     /* fires on > 0 -> <= 0 */
    SETUP(IDARootInit(mem, cd_nev, ida_roots));
    SETUP(IDASetRootDirection(mem, dirs));
  }
  double t = o->t0, t_last = o->t0;
  if (cd_nz > 0 && !status) {
    int flag = IDACalcIC(mem, IDA_YA_YDP_INIT, o->t0 + fmin(1e-6, (o->t_end - o->t0) / 10));
    if (flag < 0) {
      char msg[200];
      snprintf(msg, sizeof msg, "SUNDIALS IDA IDACalcIC returned %s", IDAGetReturnFlagName(flag));
      fail(r, msg, o->t0, o->t0, y0);
      status = 3;
    } else {
      IDAGetConsistentIC(mem, yy, yp);
    }
  }
  if (r->sens && !status) {
    double t_init = o->t0;
    IDAGetSens(mem, &t_init, r->yS);     /* the consistent s0 (corrected by IDACalcIC) */
  }
  /* one step at a time: each grid point the step passed is the cubic Hermite
   * interpolant of (y, y') at the step's ends (as crashdae/solve/ida.py), events are
   * checked once per step */
  long k = 1, n_grid = (long)floor((o->t_end - o->t0) / o->output_step + 1e-9);
  double *yk = alloc(ny, sizeof(double)), *y_prev = alloc(ny, sizeof(double));
  double *yp_prev = alloc(ny, sizeof(double));
  memcpy(y_prev, y0, ny * sizeof(double));
  memcpy(yp_prev, yp0, ny * sizeof(double));
  if (r->sens && r->sens->s_keep) {          /* the caller's buffer: no copy */
    r->s_keep.v = r->sens->s_keep;
    r->s_keep.cap = r->sens->s_keep_cap;
    r->s_keep.borrowed = 1;
  } else if (r->sens) {        /* the kept points are known: one allocation, no regrowth */
    r->s_keep.cap = (n_grid / o->keep_every + 3) * (long)r->sens->ns * ny;
    r->s_keep.v = alloc(r->s_keep.cap, sizeof(double));
  }
  if (!status) {
    evaluate_events(r, t, y0, r->ev);
    for (int i = 0; i < cd_nev; i++) r->armed[i] = r->ev[i] > 0;
    record(r, t, y0, 1);
    if (r->sens)
      for (int j = 0; j < r->sens->ns; j++)
        dbuf_push(&r->s_keep, N_VGetArrayPointer(r->yS[j]), ny);
  }
  long returns = 0;
  while (!status) {
    double tret;
    int flag = IDASolve(mem, o->t_end, &tret, yy, yp, IDA_ONE_STEP);
    if (flag >= 0 && ++returns > o->max_steps) {
      char msg[200];
      snprintf(msg, sizeof msg, "%ld internal steps before t_end = %g s (the run's step budget: "
               "too much work, a stiff or singular region)", o->max_steps, o->t_end);
      fail(r, msg, tret, tret, y0);
      status = 3;
      break;
    }
    if (flag < 0) {
      char msg[240];
      IDAGetCurrentTime(mem, &tret);
      snprintf(msg, sizeof msg, "SUNDIALS IDA %s", IDAGetReturnFlagName(flag));
      fail(r, msg, tret, t_last, y0);
      status = 3;
      break;
    }
    int stop = 0;
    if (flag == IDA_ROOT_RETURN) {
      IDAGetRootInfo(mem, found);
      for (int i = 0; i < cd_nev; i++) {
        if (found[i] < 0 && r->armed[i] && !r->seen[i]) {
          add_hit(r, i, tret);
          r->armed[i] = 0;
          if (is_terminal(r, i) && !stop) { stop = 1; r->res->end_event = i; }
        }
      }
    }
    double t_stop = stop ? tret : o->t_end, h = tret - t_last;
    for (; k <= n_grid; k++) {
      double tk = grid_time(o, k);
      if (tk > tret || !(tk < t_stop - 1e-15)) break;
      double *y_tk = grid_row(r, yk);       /* interpolated straight into its lane */
      hermite(ny, (tk - t_last) / h, h, y_prev, yp_prev, y0, yp0, y_tk);
      int keep = (k % o->keep_every) == 0;
      record_grid(r, tk, y_tk, keep);
      if (keep) keep_sensitivities(r, mem, tk);
    }
    if (tret > t_last) {
      memcpy(y_prev, y0, ny * sizeof(double));
      memcpy(yp_prev, yp0, ny * sizeof(double));
    }
    t_last = tret;
    evaluate_events(r, tret, y0, r->ev);
    for (int i = 0; i < cd_nev; i++) r->armed[i] |= r->ev[i] > 0 && !r->seen[i];
    if (stop || tret >= o->t_end * (1 - 1e-14)) {
      flush_lanes(r);
      record(r, stop ? tret : o->t_end, y0, 1);
      keep_sensitivities(r, mem, stop ? tret : o->t_end);
      break;
    }
  }
  flush_lanes(r);                         /* a failed run keeps the points it passed */
  free(yk); free(y_prev); free(yp_prev);
  long v = 0;
  if (ida_ready) {
    IDAGetNumSteps(mem, &v); r->res->steps = v;
    IDAGetNumErrTestFails(mem, &v); r->res->error_test_fails = v;
    IDAGetNumNonlinSolvIters(mem, &v); r->res->newton_iters = v;
    IDAGetNumNonlinSolvConvFails(mem, &v); r->res->newton_conv_fails = v;
  }
  if (sens_ready) {
    IDAGetSensNumNonlinSolvIters(mem, &v); r->res->sens_newton_iters = v;
    IDAGetSensNumNonlinSolvConvFails(mem, &v); r->res->sens_newton_conv_fails = v;
  }
  if (r->sens) {
    N_VDestroyVectorArray(r->yS, r->sens->ns);
    free(r->jac0); free(r->b); free(r->sens_y); free(r->sens_work); free(r->s_at);
    fun_free(&r->sens_b);
  }
  free(dirs); free(found); free(r->jac_colptr); free(r->jac_rowval);
  IDAFree(&mem); SUNLinSolFree(LS); SUNMatDestroy(A);
  if (r->corrector) SUNNonlinSolFree(r->corrector);
  if (r->states_newton) SUNNonlinSolFree(r->states_newton);
  N_VDestroy(yy); N_VDestroy(yp); N_VDestroy(atol); N_VDestroy(id);
  return status;
}

/* ---- event time between two fixed steps (crashdae/solve/events.py) ------------- */
/* all real roots of c0 + c1 s + c2 s^2 + c3 s^3 in [0, 1], by bisection between the
 * stationary points of the cubic */
static int cubic_roots_unit(const double c[4], double *roots) {
  double cuts[4] = {0.0, 0.0, 0.0, 1.0};
  int nc = 1;
  double a = 3 * c[3], b = 2 * c[2], cc = c[1];       /* derivative a s^2 + b s + cc */
  if (a != 0) {
    double disc = b * b - 4 * a * cc;
    if (disc > 0) {
      double q = -0.5 * (b + copysign(sqrt(disc), b));
      double s1 = q / a, s2 = q != 0 ? cc / q : s1;
      if (s1 > s2) { double tmp = s1; s1 = s2; s2 = tmp; }
      if (s1 > 0 && s1 < 1) cuts[nc++] = s1;
      if (s2 > 0 && s2 < 1 && s2 != s1) cuts[nc++] = s2;
    }
  } else if (b != 0) {
    double s1 = -cc / b;
    if (s1 > 0 && s1 < 1) cuts[nc++] = s1;
  }
  cuts[nc++] = 1.0;
  int n = 0;
#define CUBIC(s) (((c[3] * (s) + c[2]) * (s) + c[1]) * (s) + c[0])
  for (int i = 0; i + 1 < nc; i++) {
    double lo = cuts[i], hi = cuts[i + 1], flo = CUBIC(lo), fhi = CUBIC(hi);
    if (flo == 0) { if (n == 0 || roots[n - 1] != lo) roots[n++] = lo; continue; }
    if (fhi == 0) { roots[n++] = hi; continue; }
    if ((flo < 0) == (fhi < 0)) continue;
    for (int it = 0; it < 200 && hi - lo > 4e-16; it++) {
      double mid = 0.5 * (lo + hi), fm = CUBIC(mid);
      if ((fm < 0) == (flo < 0)) { lo = mid; flo = fm; } else hi = mid;
    }
    roots[n++] = 0.5 * (lo + hi);
  }
#undef CUBIC
  return n;
}

/* root in (tt[j-1], tt[j]] of the cubic through the 4 points around it, tt/vv of length m */
static double crossing_time(const double *tt, const double *vv, long m, long j) {
  double a = tt[j - 1], b = tt[j];
  double linear = vv[j - 1] != vv[j] ? a + (b - a) * vv[j - 1] / (vv[j - 1] - vv[j]) : b;
  if (m < 4) return linear;
  long lo = j - 2 < m - 4 ? j - 2 : m - 4;
  if (lo < 0) lo = 0;
  /* interpolating cubic in s = (t - a) / (b - a): Newton's divided differences */
  double s[4], d[4], c[4] = {0, 0, 0, 0};
  for (int i = 0; i < 4; i++) { s[i] = (tt[lo + i] - a) / (b - a); d[i] = vv[lo + i]; }
  for (int l = 1; l < 4; l++)
    for (int i = 3; i >= l; i--) d[i] = (d[i] - d[i - 1]) / (s[i] - s[i - l]);
  /* expand d0 + d1 (s-s0) + d2 (s-s0)(s-s1) + d3 (s-s0)(s-s1)(s-s2) */
  double basis[4] = {1, 0, 0, 0};
  for (int l = 0; l < 4; l++) {
    for (int q = 0; q < 4; q++) c[q] += d[l] * basis[q];
    double nb[4] = {0, 0, 0, 0};
    for (int q = 0; q < 3; q++) { nb[q + 1] += basis[q]; nb[q] -= s[l] * basis[q]; }
    memcpy(basis, nb, sizeof nb);
  }
  double roots[4];
  int n = cubic_roots_unit(c, roots);
  if (n == 0) return linear;
  double best = a + (b - a) * roots[0];
  for (int i = 1; i < n; i++) {
    double cand = a + (b - a) * roots[i];
    if (fabs(cand - linear) < fabs(best - linear)) best = cand;
  }
  return best;
}

/* ---- fixed-step BDF2 ------------------------------------------------------------ */
typedef struct {
  SUNMatrix A; SUNLinearSolver LS; N_Vector rhs, dy;
  double *y_steps, *norms, *outs, *evs;
} fixed_work;

/* n steps from the pair (y_n, y_n-1) with K Newton iterations; per step: y, norm, outputs, events */
static void fixed_chunk(run *r, fixed_work *w, const double *pair0, const double *tn, long n,
                        int K, double dt) {
  int ny = r->ny;
  double *y_n = alloc(ny, sizeof(double)), *y_nm1 = alloc(ny, sizeof(double));
  memcpy(y_n, pair0, ny * sizeof(double));
  memcpy(y_nm1, pair0 + ny, ny * sizeof(double));
  for (long s = 0; s < n; s++) {
    double *y = w->y_steps + s * ny, t = tn[s];
    for (int i = 0; i < ny; i++) y[i] = 2 * y_n[i] - y_nm1[i];
    for (int it = 0; it < K; it++) {
      const double *in[7] = {y, y_n, y_nm1, &t, &dt, r->p, r->q};
      double *out[2] = {N_VGetArrayPointer(w->rhs), SM_DATA_S(w->A)};
      fun_call(&r->bdf2_system, in, 7, out, 2);
      int bad = SUNLinSolSetup(w->LS, w->A) || SUNLinSolSolve(w->LS, w->A, w->dy, w->rhs, 0.0);
      double *d = N_VGetArrayPointer(w->dy);
      for (int i = 0; i < ny; i++) y[i] -= bad ? NAN : d[i];
    }
    const double *in[7] = {y, y_n, y_nm1, &t, &dt, r->p, r->q};
    double *out[3] = {w->norms + s, w->outs + s * cd_nrec, w->evs + s * cd_nev};
    fun_call(&r->bdf2_check, in, 7, out, 3);
    memcpy(y_nm1, y_n, ny * sizeof(double));
    memcpy(y_n, y, ny * sizeof(double));
  }
  free(y_n); free(y_nm1);
}

static int solve_fixed(run *r, SUNContext ctx, const double *y0, const double *yp0) {
  const cd_options *o = r->opt;
  int ny = r->ny, nev = cd_nev;
  double dt = o->fixed_dt, t0 = o->t0;
  long record_every = lround(o->output_step / dt), keep_every = lround(o->keep_every * o->output_step / dt);
  if (record_every < 1) record_every = 1;
  if (keep_every < 1) keep_every = 1;
  fixed_work w;
  w.A = csc_matrix(cd_bdf2_system_sparsity_out(1), ctx);
  w.rhs = need(N_VNew_Serial(ny, ctx), "N_VNew_Serial");
  w.dy = need(N_VNew_Serial(ny, ctx), "N_VNew_Serial");
  w.LS = need(SUNLinSol_KLU(w.rhs, w.A, ctx), "SUNLinSol_KLU");
  int status = 0, ended = 0;
  SETUP(SUNLinSolInitialize(w.LS));
  w.y_steps = alloc(CHUNK * ny, sizeof(double));
  w.norms = alloc(CHUNK, sizeof(double));
  w.outs = alloc(CHUNK * cd_nrec, sizeof(double));
  w.evs = alloc(CHUNK * nev, sizeof(double));
  double *pair = alloc(2 * ny, sizeof(double)), *tn = alloc(CHUNK, sizeof(double));
  double *ev_prev = alloc(nev, sizeof(double));
  double *tt = alloc(CHUNK + 1, sizeof(double)), *vv = alloc(CHUNK + 1, sizeof(double));
  for (int i = 0; i < ny; i++) { pair[i] = y0[i]; pair[ny + i] = y0[i] - dt * yp0[i]; }
  long n_total = (long)ceil((o->t_end - t0) / dt - 1e-9), done = 0;
  record(r, t0, y0, 1);
  evaluate_events(r, t0, y0, ev_prev);
  for (int i = 0; i < nev; i++) r->armed[i] = ev_prev[i] > 0;
  while (!status && done < n_total && !ended) {
    long n_use = n_total - done < CHUNK ? n_total - done : CHUNK;
    for (long j = 0; j < n_use; j++) tn[j] = t0 + dt * (double)(done + 1 + j);
    int K = NEWTON_ITERS;
    for (;;) {
      fixed_chunk(r, &w, pair, tn, n_use, K, dt);
      int ok = 1;
      for (long j = 0; j < n_use; j++) ok &= w.norms[j] <= NEWTON_TOL;
      if (ok || K == NEWTON_ITERS_MAX) break;
      r->res->redone_chunks++;                /* the rejected attempt's work counts */
      r->residual_evals += n_use * (K + 1);
      r->res->newton_iters += n_use * K;
      K = NEWTON_ITERS_MAX;
    }
    long cut = n_use;
    for (long k = 0; k < n_use && !ended; k++) {
      const double *ev = w.evs + k * nev;
      for (int i = 0; i < nev; i++) {
        int fired = r->armed[i] && ev[i] <= 0;
        r->armed[i] = (r->armed[i] || ev[i] > 0) && !fired;
        if (!fired || r->seen[i]) continue;
        tt[0] = tn[0] - dt; vv[0] = ev_prev[i];
        for (long q = 0; q < n_use; q++) { tt[q + 1] = tn[q]; vv[q + 1] = w.evs[q * nev + i]; }
        add_hit(r, i, crossing_time(tt, vv, n_use + 1, k + 1));
        if (is_terminal(r, i) && !ended) { ended = 1; r->res->end_event = i; }
      }
      if (ended) cut = k + 1;
    }
    for (long k = 0; k < cut; k++) {
      if (!(w.norms[k] <= NEWTON_TOL)) {
        char msg[200];
        snprintf(msg, sizeof msg, "Newton (%d iterations) left |F| = %.3g > %g: step dt = %g s too large",
                 K, w.norms[k], NEWTON_TOL, dt);
        fail(r, msg, tn[k], tn[k], w.y_steps + k * ny);
        status = 3;
        break;
      }
    }
    if (status) break;
    for (int i = 0; i < nev; i++) ev_prev[i] = w.evs[(n_use - 1) * nev + i];
    for (long k = 0; k < cut; k++) {
      int rec = (done + k + 1) % record_every == 0 || k == cut - 1;
      int keep = (done + k + 1) % keep_every == 0 || k == cut - 1;
      if (rec) {
        dbuf_push(&r->t, tn + k, 1);
        dbuf_push(&r->rec, w.outs + k * cd_nrec, cd_nrec);
      }
      if (keep) {
        dbuf_push(&r->t_keep, tn + k, 1);
        dbuf_push(&r->y_keep, w.y_steps + k * ny, ny);
      }
    }
    /* the next pair (y_n, y_n-1): the last two accepted steps */
    memcpy(pair + ny, cut >= 2 ? w.y_steps + (cut - 2) * ny : pair, ny * sizeof(double));
    memcpy(pair, w.y_steps + (cut - 1) * ny, ny * sizeof(double));
    r->residual_evals += cut * (K + 1);
    r->res->newton_iters += cut * K;
    done += cut;
    r->res->steps = done;
  }
  r->jacobian_evals = r->res->newton_iters;
  free(pair); free(tn); free(ev_prev); free(tt); free(vv);
  free(w.y_steps); free(w.norms); free(w.outs); free(w.evs);
  SUNLinSolFree(w.LS); SUNMatDestroy(w.A); N_VDestroy(w.rhs); N_VDestroy(w.dy);
  return status;
}

/* ---- entry points -------------------------------------------------------------- */
int cd_dimensions(int *nx, int *nz, int *np, int *nrec, int *nev) {
  *nx = cd_nx; *nz = cd_nz; *np = cd_np; *nrec = cd_nrec; *nev = cd_nev;
  return 0;
}

int cd_simulate(const double *p, const cd_options *opt, cd_result *res) {
  double wall0 = now_s();
  run r;
  memset(&r, 0, sizeof r);
  memset(res, 0, sizeof *res);
  jmp_buf jump;
  if (setjmp(jump)) {                   /* an allocation or constructor failed */
    setup_jump = NULL;
    free(res->y_state);
    res->y_state = NULL;                /* no state to report */
    res->status = 3;
    res->t_fail = res->t_state = opt->t0;
    snprintf(res->message, sizeof res->message, "%s", setup_cause);
    return 3;
  }
  setup_jump = &jump;
  r.p = p; r.q = derived_parameters(p); r.opt = opt; r.res = res; r.ny = cd_nx + cd_nz;
  r.sens = opt->sens && opt->sens->ns > 0 ? opt->sens : NULL;
  r.converged_at = NAN;
  if (opt->out_cap > 0) {
    r.t = borrowed(opt->t_buf, opt->out_cap);
    r.rec = borrowed(opt->rec_buf, opt->out_cap * cd_nrec);
    r.t_keep = borrowed(opt->t_keep_buf, opt->keep_cap);
    r.y_keep = borrowed(opt->y_keep_buf, opt->keep_cap * r.ny);
  }
  res->end_event = -1;
  res->y_state = alloc(r.ny, sizeof(double));
  r.armed = alloc(cd_nev, sizeof(int)); r.seen = alloc(cd_nev, sizeof(int));
  r.ev = alloc(cd_nev, sizeof(double));
  r.rec_now = alloc(cd_nrec, sizeof(double));
  lanes_init(&r);
  r.hit_event = alloc(cd_nev, sizeof(int)); r.hit_t = alloc(cd_nev, sizeof(double));
  r.hit_terminal = alloc(cd_nev, sizeof(int));
  fun_init(&r.residual, cd_residual, cd_residual_work);
  fun_init(&r.jacobian, cd_jacobian, cd_jacobian_work);
  fun_init(&r.outputs, cd_outputs, cd_outputs_work);
  fun_init(&r.events, cd_events, cd_events_work);
  fun_init(&r.bdf2_system, cd_bdf2_system, cd_bdf2_system_work);
  fun_init(&r.bdf2_check, cd_bdf2_check, cd_bdf2_check_work);
  SUNContext ctx = NULL;
  if (SUNContext_Create(NULL, &ctx)) need(NULL, "SUNContext_Create");
  double *y0 = alloc(r.ny, sizeof(double)), *yp0 = alloc(r.ny, sizeof(double));
  int status = initial_values(&r, ctx, y0, yp0) ? 0 : 3;
  if (!status && r.sens && opt->fixed_dt > 0) {
    fail(&r, "sensitivities need the adaptive solver (IDAS), not the fixed step", opt->t0,
         opt->t0, y0);
    status = 3;
  }
  if (!status)
    status = opt->fixed_dt > 0 ? solve_fixed(&r, ctx, y0, yp0) : solve_ida(&r, ctx, y0, yp0);
  if (!status && r.sens && (r.s_keep.overflow ||
                            r.s_keep.n != r.t_keep.n * (long)r.sens->ns * r.ny)) {
    fail(&r, "the caller's sensitivity buffer is too small for the kept points", opt->t0,
         opt->t0, y0);                    /* never half a result: s_keep_cap is a bound */
    status = 3;
  }
  if (!status && (r.t.overflow || r.rec.overflow || r.t_keep.overflow || r.y_keep.overflow)) {
    fail(&r, "the caller's output buffers are too small for the output grid", opt->t0,
         opt->t0, y0);                    /* never half a result: out_cap is a bound */
    status = 3;
  }
  res->status = status;
  res->n_out = r.t.n; res->t = r.t.v; res->rec = r.rec.v;
  res->n_keep = r.t_keep.n; res->t_keep = r.t_keep.v; res->y_keep = r.y_keep.v;
  res->outputs_borrowed = opt->out_cap > 0;
  res->s_keep = r.s_keep.borrowed ? NULL : r.s_keep.v;
  res->sens_residual_evals = r.sens_residual_evals;
  res->n_hits = r.n_hits; res->hit_event = r.hit_event; res->hit_t = r.hit_t;
  res->hit_terminal = r.hit_terminal;
  res->residual_evals = r.residual_evals;
  res->jacobian_evals = r.jacobian_evals;
  free(y0); free(yp0); free(r.armed); free(r.seen); free(r.ev); free(r.q); free(r.rec_now);
  lanes_free(&r.lanes);
  fun_free(&r.residual); fun_free(&r.jacobian); fun_free(&r.outputs);
  fun_free(&r.events); fun_free(&r.bdf2_system); fun_free(&r.bdf2_check);
  SUNContext_Free(&ctx);
  setup_jump = NULL;
  res->wall_s = now_s() - wall0;
  return status;
}

void cd_free(cd_result *res) {
  if (!res->outputs_borrowed) {
    free(res->t); free(res->rec); free(res->t_keep); free(res->y_keep);
  }
  free(res->s_keep);
  free(res->hit_event); free(res->hit_t); free(res->hit_terminal); free(res->y_state);
  memset(res, 0, sizeof *res);
}

int cd_outputs_on(const double *p, long n, const double *t, const double *y, double *out) {
  fun f;
  int ny = cd_nx + cd_nz, flag = 0;
  jmp_buf jump;
  if (setjmp(jump)) { setup_jump = NULL; return -1; }     /* out of memory */
  setup_jump = &jump;
  double *q = derived_parameters(p);
  long k = 0;
  if (cd_outputs_lanes_n) {                 /* LANES points at a time (codegen/lanes.py) */
    int m = cd_outputs_lanes_n;
    double *w = alloc(cd_outputs_lanes_work, sizeof(double));
    const double **rows = alloc(m, sizeof(double *));
    double **outs = alloc(m, sizeof(double *));
    for (; k + m <= n; k += m) {
      for (int l = 0; l < m; l++) {
        rows[l] = y + (k + l) * ny;
        outs[l] = out + (k + l) * cd_nrec;
      }
      cd_outputs_lanes(t + k, rows, p, q, outs, w);
    }
    free(w); free(rows); free(outs);
  }
  fun_init(&f, cd_outputs, cd_outputs_work);
  for (; k < n && !flag; k++) {
    const double *in[5] = {t + k, y + k * ny, y + k * ny + cd_nx, p, q};
    double *o = out + k * cd_nrec;
    flag = fun_call(&f, in, 5, &o, 1);
  }
  fun_free(&f);
  free(q);
  setup_jump = NULL;
  return flag;
}
