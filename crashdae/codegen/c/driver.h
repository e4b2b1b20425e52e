/* crashdae's driver for an exported model: SUNDIALS IDAS with KLU (optionally with
 * forward sensitivities), or fixed-step BDF2.
 * Used by main.c (the standalone `simulate`) and, through ctypes, by crashdae's
 * `native` backend: one implementation for both. */
#ifndef CRASHDAE_DRIVER_H
#define CRASHDAE_DRIVER_H

#include "crashdae_model.h"

/* Forward sensitivities s_j = dy/dp_j of ns chosen parameters (IDAS, staggered;
 * by default the driver's corrector, one exact Newton step a step: driver.c,
 * exact_corrector).  The sensitivity residual is dF/dy s_j + dF/dy' s_j' + dF/dp_j,
 * with dF/dy from cd_jacobian at cj = 0, dF/dy' s' = [s_x'; 0] (the residual is
 * [x' - f; g]) and dF/dp_j (total, through q) from `b`, a Function generated for
 * the chosen parameters (crashdae/solve/forward.py). */
typedef struct {
  int ns;
  /* initial s_x = dx0/dp (ns x (nx + nz), row-major; the z part is ignored): the
   * driver makes s_z and s' consistent (driver.c, consistent_sensitivities) */
  const double *s0;
  const double *pbar;       /* ns: parameter scales, sensitivity tolerance atol / pbar_j */
  const double *dq_dp;      /* nonzeros of dq/dp_chosen in the pattern of b's input 5 */
  cd_eval_fn b; cd_work_fn b_work;   /* (t, y, y', p, q, dq/dp) -> dF/dp (ny x ns, dense) */
  int error_control;        /* 1: sensitivities take part in IDAS's error test */
  int idas_corrector;       /* 1: IDAS's own corrector, iterating on the states' iteration
                             * matrix, instead of the driver's exact one (driver.c) */
  /* optional: the caller's buffer for s on the kept points (s_keep_cap doubles); the
   * result's s_keep is then NULL and the caller reads its own buffer */
  double *s_keep; long s_keep_cap;
} cd_sensitivity;

typedef struct {
  double t0, t_end, output_step;
  double rtol, atol;        /* IDA: atol applies to each unknown times its scale */
  double max_step;          /* IDA: 0 = no limit */
  double fixed_dt;          /* > 0: fixed-step BDF2 with this step instead of IDA */
  int keep_every;           /* full state on every keep_every-th output point */
  const int *terminal;      /* per event (cd_nev entries): 1 = ends the run, 0 = recorded only */
  const cd_sensitivity *sens; /* NULL: no sensitivities (IDAS only, not the fixed step) */
  long max_steps;           /* IDA: the step budget (cd_step_budget) */
  /* optional: the caller's buffers for the output grid (out_cap points: t_buf, and
   * rec_buf with cd_nrec values each) and the kept points (keep_cap points: t_keep_buf,
   * y_keep_buf with nx + nz values each); the result then points into them, cd_free
   * leaves them, and a run that would overflow them fails instead (out_cap 0: the
   * driver allocates) */
  double *t_buf, *rec_buf, *t_keep_buf, *y_keep_buf;
  long out_cap, keep_cap;
} cd_options;

/* the step budget of a run, as crashdae/core/plan.py: step_budget */
#define CD_STEPS_PER_OUTPUT_INTERVAL 2L
#define CD_MIN_STEP_BUDGET 20000L
static inline long cd_step_budget(double t_span, double output_step) {
  long intervals = output_step > 0 ? (long)(t_span / output_step + 0.5) : 0;
  long steps = CD_STEPS_PER_OUTPUT_INTERVAL * intervals;
  return steps > CD_MIN_STEP_BUDGET ? steps : CD_MIN_STEP_BUDGET;
}

typedef struct {
  /* output grid and the recorded outputs on it (row-major, n_out x cd_nrec) */
  long n_out; double *t; double *rec;
  /* full state y = [x; z] on every keep_every-th point (row-major, n_keep x (nx + nz)) */
  long n_keep; double *t_keep; double *y_keep;
  /* with sensitivities: s on the same points (n_keep x ns x (nx + nz), row-major) */
  double *s_keep; long sens_residual_evals, sens_newton_iters, sens_newton_conv_fails;
  /* located events in time order, each fired once */
  int n_hits; int *hit_event; double *hit_t; int *hit_terminal;
  int end_event;            /* index of the terminal event that ended the run, -1: t_end */
  /* statistics */
  long steps, residual_evals, jacobian_evals, newton_iters, error_test_fails,
       newton_conv_fails, redone_chunks;
  double wall_s;
  /* failure: status 0 ok, 3 solver failure; where and why */
  int status; double t_fail, t_state; double *y_state; char message[512];
  int outputs_borrowed;     /* t, rec, t_keep, y_keep are the caller's (cd_options) */
} cd_result;

/* Integrate from consistent initial values; res is filled (free it with cd_free). */
int cd_simulate(const double *p, const cd_options *opt, cd_result *res);
void cd_free(cd_result *res);
/* the recorded outputs at n points t[k], y[k] (row-major n x (nx + nz)) into out (n x nrec) */
int cd_outputs_on(const double *p, long n, const double *t, const double *y, double *out);
/* sizes of the model, so that a caller can check it loaded what it expects */
int cd_dimensions(int *nx, int *nz, int *np, int *nrec, int *nev);

#endif
