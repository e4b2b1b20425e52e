/* The interface between a model exported by `crashdae export` and its driver.
 *
 * model.c (CasADi-generated) defines the model's Functions; model_info.c
 * (written by crashdae) its names, defaults, scales, events and summary rules.
 * Every cd_* Function has CasADi's calling convention:
 *   int f(const double **arg, double **res, long long *iw, double *w, int mem)
 * with f_work() giving the sizes of arg, res, iw and w, except that every arg
 * and res pointer must be set (the generated code does not test them for
 * null, as CasADi's own does: codegen/generate.py).  Vectors are dense,
 * y = [x; z] (differential states, then algebraic variables); matrices are
 * compressed sparse columns, their pattern from f_sparsity_out(i).
 */
#ifndef CRASHDAE_MODEL_H
#define CRASHDAE_MODEL_H

typedef long long cd_int;
typedef int (*cd_eval_fn)(const double **arg, double **res, cd_int *iw, double *w, int mem);
typedef int (*cd_work_fn)(cd_int *sz_arg, cd_int *sz_res, cd_int *sz_iw, cd_int *sz_w);
typedef const cd_int *(*cd_sparsity_fn)(cd_int i);

#define CD_DECLARE(name) \
  int name(const double **arg, double **res, cd_int *iw, double *w, int mem); \
  int name##_work(cd_int *sz_arg, cd_int *sz_res, cd_int *sz_iw, cd_int *sz_w); \
  const cd_int *name##_sparsity_out(cd_int i);

/* q = cd_derived(p): the parameter-only subexpressions, once per run; the
 * functions below take it as their last input */
CD_DECLARE(cd_derived)       /* (p) -> q                                     */
CD_DECLARE(cd_residual)      /* (t, y, y', p, q) -> F                        */
CD_DECLARE(cd_jacobian)      /* (t, y, y', p, cj, q) -> dF/dy + cj dF/dy'    */
CD_DECLARE(cd_outputs)       /* (t, x, z, p, q) -> recorded outputs          */
CD_DECLARE(cd_events)        /* (t, x, z, p, q) -> event functions (> 0 valid) */
CD_DECLARE(cd_x0)            /* (p) -> initial differential states           */
CD_DECLARE(cd_z_guess)       /* (p) -> guess of the algebraic variables      */
CD_DECLARE(cd_ic_system)     /* (z, t, x, p, q) -> (g, dg/dz)                */
CD_DECLARE(cd_bdf2_system)   /* (y, y_n, y_n-1, t, dt, p, q) -> (F, iteration matrix) */
CD_DECLARE(cd_bdf2_check)    /* (y, y_n, y_n-1, t, dt, p, q) -> (|F| norm, outputs, events) */

/* How a summary value is read from a recorded signal (model_info.c). */
enum cd_rule_kind {
  CD_MIN_REFINED = 0,   /* minimum, parabola through the 3 points around it (and its time) */
  CD_MAX = 1,           /* maximum sample (and its time) */
  CD_NEG_MIN = 2,       /* minus the minimum sample */
  CD_AT_MAX_OF = 3,     /* this signal at the sample where signal `of` is largest */
  CD_EVENT_TIME = 4,    /* time of event `before` (null if it did not occur) */
  CD_NULL = 5,          /* not defined for this model: null */
  CD_AT_EVENT = 6,      /* this signal at the time of event `before`, linear between
                           output points (null if the event did not occur) */
  /* the further readings (crashdae/core/plan.py, which says what each reads) */
  CD_FILTERED_MIN = 7, CD_AT_START, CD_AT_END, CD_MAX_DRIFT, CD_TIME_OF_MAX, CD_TIME_BEYOND,
  CD_LONGEST_BEYOND, CD_AT_MOST, CD_AT_LEAST, CD_BELOW, CD_CONSTANT, CD_ON_CUT, CD_OWN_PEAK,
  CD_OWN_PEAK_TIME, CD_STILL_RISING, CD_TEXT, CD_PARAMETER, CD_SETTING, CD_OVERRIDES,
  CD_PARAMETERS_FILE
};

typedef struct {
  const char *group;       /* JSON object it belongs to, or "" for top level */
  const char *key;
  int kind;
  int signal;              /* index into the recorded outputs */
  int of;                  /* CD_AT_MAX_OF: the signal whose maximum picks the sample */
  int before;              /* event index bounding the window (t <= t_event), or -1 */
  const char *time_group;  /* JSON object for the time of the value, or "" */
  double level;            /* the kind's number (CFC class, level, limit, cut shift) */
  const char *text;        /* CD_TEXT, CD_OVERRIDES: JSON text */
} cd_rule;

/* model_info.c: the model's structure (what the driver needs) */
extern const char *cd_model_name;
extern const int cd_nx, cd_nz, cd_np, cd_nq, cd_nrec, cd_nev;
extern const char *cd_param_names[], *cd_param_units[];
extern const char *cd_unknown_names[];       /* nx + nz */
extern const double cd_unknown_scales[];     /* nx + nz: atol is atol * scale */
extern const char *cd_record_names[];
extern const char *cd_event_names[];

/* model_run.c: one run's values and reporting (what `simulate` adds; the native
 * backend passes these from Python instead) */
extern const double cd_param_defaults[];
extern const int cd_event_terminal[];
extern const char *cd_event_terminal_keys[]; /* setting that makes the event terminal, or "" */
extern const int cd_nhist, cd_nrules;
extern const char *cd_history_names[];       /* history.csv columns after t_s */
extern const int cd_history_signals[];
extern const cd_rule cd_rules[];
/* a criterion still rising in a run's last window (crashdae/analysis/peaks.py) */
extern const double cd_settled_window_s, cd_settled_rel;
/* the default history.csv's most numbers (crashdae/core/plan.py: HISTORY_NUMBERS) */
extern const long cd_history_numbers;
/* run settings, by their --set key: t_end, output step, rtol, atol, max step */
enum { CD_T_END = 0, CD_OUTPUT_STEP = 1, CD_RTOL = 2, CD_ATOL = 3, CD_MAX_STEP = 4, CD_NSETTINGS = 5 };
extern const char *cd_setting_keys[CD_NSETTINGS];   /* "" where the case has no such key */
extern const double cd_setting_defaults[CD_NSETTINGS];
extern const int cd_keep_every;                     /* full state on every n-th output point */

/* model_checks.c and model_margins.c: the checks of values, as the Python loaders make
 * them (crashdae/core/relations.py).  A bound: kind 0 on parameter `index`, kind 1 on run
 * setting `index`; outside it the value is refused, or (warn) the run goes on with a
 * warning line.  A margin: cd_margins(p) -> one value per relation between keys, > 0
 * where it holds; cd_margin_reads[i] the parameters it reads (-1 after the last). */
#define CD_MARGIN_READS 6
typedef struct {
  int kind, index;
  double lo, hi;
  int lo_open, hi_open, warn;
  const char *text, *note;
} cd_bound;
extern const int cd_nbounds, cd_nmargins;
extern const cd_bound cd_bounds[];
extern const char *cd_margin_keys[], *cd_margin_reasons[];
extern const int cd_margin_reads[][CD_MARGIN_READS];
CD_DECLARE(cd_margins)       /* (p) -> margins of the relations between keys   */

#endif
