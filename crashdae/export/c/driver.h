/* crashdae's driver for an exported model: SUNDIALS IDA with KLU, or fixed-step BDF2.
 * Used by main.c (the standalone `simulate`) and, through ctypes, by crashdae's
 * `native` backend: one implementation for both. */
#ifndef CRASHDAE_DRIVER_H
#define CRASHDAE_DRIVER_H

typedef struct {
  double t0, t_end, output_step;
  double rtol, atol;        /* IDA: atol applies to each unknown times its scale */
  double max_step;          /* IDA: 0 = no limit */
  double fixed_dt;          /* > 0: fixed-step BDF2 with this step instead of IDA */
  int keep_every;           /* full state on every keep_every-th output point */
  const int *terminal;      /* per event (cd_nev entries): 1 = ends the run, 0 = recorded only */
} cd_options;

typedef struct {
  /* output grid and the recorded outputs on it (row-major, n_out x cd_nrec) */
  long n_out; double *t; double *rec;
  /* full state y = [x; z] on every keep_every-th point (row-major, n_keep x (nx + nz)) */
  long n_keep; double *t_keep; double *y_keep;
  /* located events in time order, each fired once */
  int n_hits; int *hit_event; double *hit_t; int *hit_terminal;
  int end_event;            /* index of the terminal event that ended the run, -1: t_end */
  /* statistics */
  long steps, residual_evals, jacobian_evals, newton_iters, error_test_fails,
       newton_conv_fails, redone_chunks;
  double wall_s;
  /* failure: status 0 ok, 3 solver failure; where and why */
  int status; double t_fail, t_state; double *y_state; char message[512];
} cd_result;

/* Integrate from consistent initial values; res is filled (free it with cd_free). */
int cd_simulate(const double *p, const cd_options *opt, cd_result *res);
void cd_free(cd_result *res);
/* the recorded outputs at n points t[k], y[k] (row-major n x (nx + nz)) into out (n x nrec) */
int cd_outputs_on(const double *p, long n, const double *t, const double *y, double *out);
/* sizes of the model, so that a caller can check it loaded what it expects */
int cd_dimensions(int *nx, int *nz, int *np, int *nrec, int *nev);

#endif
