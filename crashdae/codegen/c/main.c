/* `simulate`: the standalone program of a model exported by `crashdae export`.
 *
 *   simulate [--params FILE] [--out DIR] [--fixed DT] [KEY=VALUE ...]
 *
 * Reads the parameter file (default: parameters.txt beside the program),
 * applies KEY=VALUE overrides, integrates (IDAS + KLU, or fixed-step BDF2 with
 * --fixed DT) and writes DIR/history.csv and DIR/summary.json (default DIR: .).
 * Every value is checked as crashdae's loaders check it (model_checks.c): bad input is
 * one line `error: ...` and exit code 2, a value outside the range the model was
 * checked on one line `warning: ...`; solver failure: exit 3.
 */
#include <errno.h>
#include <math.h>
#include <sys/stat.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "crashdae_model.h"
#include "driver.h"
#include "summary.h"

/* the default history.csv holds at most cd_history_numbers numbers (about 4 MB) */
#define HISTORY_NUMBERS cd_history_numbers
#define EXIT_BAD_INPUT 2
#define EXIT_SOLVER_FAILED 3

static void usage(FILE *f) {
  fprintf(f, "usage: simulate [--params FILE] [--out DIR] [--fixed DT] [--output-step DT] "
             "[KEY=VALUE ...]\n"
             "  model: %s\n"
             "  --params FILE  parameter file (default: parameters.txt beside this program)\n"
             "  --out DIR      folder for history.csv and summary.json (default: .)\n"
             "  --fixed DT     fixed-step BDF2 with step DT (s) instead of adaptive IDAS + KLU\n"
             "  --output-step DT  history.csv every DT s, a multiple of the output grid's step\n"
             "                 (0: every grid point; default: the grid thinned 1, 2, 5, 10, 20, ...\n"
             "                 times to at most %ld numbers, a few MB); the summary reads the\n"
             "                 whole grid either way\n"
             "  KEY=VALUE      override one parameter or run setting of the file\n"
             "example: simulate --out run13 scenario.velocity_mps=13\n", cd_model_name,
          HISTORY_NUMBERS);
}

static void bad_input(const char *fmt, const char *a, const char *b) {
  fprintf(stderr, "error: ");
  fprintf(stderr, fmt, a, b);
  fputc('\n', stderr);
  exit(EXIT_BAD_INPUT);
}

static void *alloc(size_t n, size_t size) {
  void *v = calloc(n > 0 ? n : 1, size);
  if (!v) {
    fprintf(stderr, "error: out of memory (%zu bytes)\n", n * size);
    exit(EXIT_SOLVER_FAILED);
  }
  return v;
}

/* the %g of a value after a message */
static void bad_value(const char *origin, const char *key, const char *text, double v,
                      const char *note) {
  fprintf(stderr, "error: %s: %s: %s (got %g%s)\n", origin, key, text, v, note);
  exit(EXIT_BAD_INPUT);
}

/* every key the parameter file may set: the model's parameters and the run settings;
 * where each parameter's value came from (file:line or the command line) */
typedef struct {
  double *params, settings[CD_NSETTINGS];
  int *terminal;
  char **param_origin, *setting_origin[CD_NSETTINGS];
} inputs;

/* a key given twice in one place is refused: neither value silently wins (a command-line
 * value over the file's is what overrides are for) */
static void note_origin(char **slot, const char *origin, const char *key) {
  if (*slot) {
    int file_then_line = strchr(*slot, ':') && strchr(origin, ':');
    int both_line = !strcmp(*slot, "command line") && !strcmp(origin, "command line");
    if (file_then_line || both_line)
      bad_input("%s: %s: set twice; give each key once", origin, key);
    free(*slot);
  }
  *slot = strdup(origin);
}

static int set_value(inputs *in, const char *key, double value, const char *origin) {
  for (int i = 0; i < cd_np; i++)
    if (!strcmp(key, cd_param_names[i])) {
      note_origin(&in->param_origin[i], origin, key);
      in->params[i] = value;
      return 1;
    }
  for (int i = 0; i < CD_NSETTINGS; i++)
    if (cd_setting_keys[i][0] && !strcmp(key, cd_setting_keys[i])) {
      note_origin(&in->setting_origin[i], origin, key);
      in->settings[i] = value;
      return 1;
    }
  int found = 0;
  for (int i = 0; i < cd_nev; i++)
    if (cd_event_terminal_keys[i][0] && !strcmp(key, cd_event_terminal_keys[i])) {
      in->terminal[i] = value != 0;
      found = 1;
    }
  return found;
}

static char *trim(char *s) {
  while (*s == ' ' || *s == '\t') s++;
  char *e = s + strlen(s);
  while (e > s && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\n' || e[-1] == '\r')) *--e = 0;
  return s;
}

/* "KEY = VALUE": the value as a finite number, or true/false */
static void assign(inputs *in, char *text, const char *origin) {
  char *eq = strchr(text, '=');
  if (!eq) bad_input("%s: %s: expected KEY=VALUE", origin, trim(text));
  *eq = 0;
  char *key = trim(text), *raw = trim(eq + 1), *end;
  double value;
  if (!strcmp(raw, "true")) value = 1;
  else if (!strcmp(raw, "false")) value = 0;
  else {
    errno = 0;
    value = strtod(raw, &end);
    if (end == raw || *trim(end) || errno == ERANGE)
      bad_input("%s: %s: expected a number", origin, key);
    if (!isfinite(value)) bad_input("%s: %s: must be finite", origin, key);
  }
  if (!set_value(in, key, value, origin)) bad_input("%s: %s: unknown key", origin, key);
}

static void read_parameters(inputs *in, const char *path) {
  FILE *f = fopen(path, "r");
  if (!f) bad_input("%s: %s", path, strerror(errno));
  char line[4096], origin[4200];
  int n = 0;
  while (fgets(line, sizeof line, f)) {
    n++;
    char *hash = strchr(line, '#');
    if (hash) *hash = 0;
    char *s = trim(line);
    if (!*s) continue;
    snprintf(origin, sizeof origin, "%s:%d", path, n);
    assign(in, s, origin);
  }
  fclose(f);
}

/* ---- outputs ---------------------------------------------------------------------- */
/* mkdir -p, before the run: a folder that cannot be made is bad input, not a lost run */
static void make_dirs(const char *dir) {
  char path[4096];
  snprintf(path, sizeof path, "%s", dir);
  for (char *s = path + 1; ; s++) {
    if (*s == '/' || *s == 0) {
      char c = *s;
      *s = 0;
      if (mkdir(path, 0777) && errno != EEXIST) bad_input("--out: %s: %s", path, strerror(errno));
      *s = c;
      if (!c) break;
    }
  }
  struct stat st;
  if (stat(dir, &st) || !S_ISDIR(st.st_mode)) bad_input("--out: %s: %s", dir, "not a folder");
}

static FILE *open_tmp(const char *dir, const char *name, char *tmp, char *final) {
  snprintf(final, 4096, "%s/%s", dir, name);
  snprintf(tmp, 4096, "%s/.%s.tmp", dir, name);
  FILE *f = fopen(tmp, "w");
  if (!f) bad_input("%s: cannot write (%s)", final, strerror(errno));
  return f;
}

static void commit(FILE *f, const char *tmp, const char *final) {
  if (fclose(f) || rename(tmp, final)) bad_input("%s: cannot write (%s)", final, strerror(errno));
}

/* one row's numbers (%.10g: at most 17 characters each) into line; returns its length */
static size_t history_row(char *line, const cd_result *r, long k) {
  size_t n = (size_t)snprintf(line, 32, "%.10g", r->t[k]);
  for (int j = 0; j < cd_nhist; j++)
    n += (size_t)snprintf(line + n, 32, ",%.10g", r->rec[k * cd_nrec + cd_history_signals[j]]);
  line[n++] = '\r';                                 /* as Python's csv module writes */
  line[n++] = '\n';
  return n;
}

/* every stride-th output point, and the last */
static void write_history(const char *dir, const cd_result *r, long stride) {
  char tmp[4096], final[4096];
  FILE *f = open_tmp(dir, "history.csv", tmp, final);
  setvbuf(f, NULL, _IOFBF, 1 << 20);                 /* rows go out in 1 MiB blocks */
  fprintf(f, "t_s");
  for (int j = 0; j < cd_nhist; j++) fprintf(f, ",%s", cd_history_names[j]);
  fprintf(f, "\r\n");
  char *line = alloc((size_t)(cd_nhist + 1) * 32 + 2, 1);
  for (long k = 0; k < r->n_out; k += stride) fwrite(line, 1, history_row(line, r, k), f);
  if ((r->n_out - 1) % stride) fwrite(line, 1, history_row(line, r, r->n_out - 1), f);
  free(line);
  commit(f, tmp, final);
}

/* the history's stride on the output grid: --output-step (a whole multiple of the grid's
   step; 0 every point), or the default thinning */
static long history_stride(double history_step, double grid_step, double t_end) {
  if (history_step == 0) return 1;
  if (history_step > 0) {
    double k = history_step / grid_step;
    if (!(k >= 1 - 1e-9) || fabs(k - floor(k + 0.5)) > 1e-9 * k) {
      char got[160];
      snprintf(got, sizeof got, "%g s is not a whole multiple of the grid step %g s", history_step, grid_step);
      bad_input("--output-step: %s%s", got, "");
    }
    return (long)floor(k + 0.5);
  }
  double numbers = (t_end / grid_step + 1) * (cd_nhist + 1);
  long stride = 1;
  for (int decade = 0; numbers / stride > HISTORY_NUMBERS; decade++)
    for (int m = 0; m < 3 && numbers / stride > HISTORY_NUMBERS; m++)
      stride = (long)((m == 0 ? 2 : m == 1 ? 5 : 10) * pow(10, decade) + 0.5);
  return stride;
}

static void write_summary(const char *dir, const cd_result *r, const cd_run_info *run) {
  char tmp[4096], final[4096];
  FILE *f = open_tmp(dir, "summary.json", tmp, final);
  cd_write_summary(f, r, run);
  commit(f, tmp, final);
}

/* ---- checks of the settings ---------------------------------------------------------- */
static void check_settings(const inputs *in, double fixed_dt) {
  const double *s = in->settings;
  const char *k[CD_NSETTINGS];
  for (int i = 0; i < CD_NSETTINGS; i++) k[i] = cd_setting_keys[i][0] ? cd_setting_keys[i] : "setting";
  if (!(s[CD_T_END] > 0)) bad_input("%s: %s", k[CD_T_END], "must be > 0");
  if (!(s[CD_OUTPUT_STEP] > 0)) bad_input("%s: %s", k[CD_OUTPUT_STEP], "must be > 0");
  if (!(s[CD_RTOL] >= 1e-14 && s[CD_RTOL] <= 0.1)) bad_input("%s: %s", k[CD_RTOL], "must be in [1e-14, 0.1]");
  if (!(s[CD_ATOL] >= 1e-20)) bad_input("%s: %s", k[CD_ATOL], "must be >= 1e-20");
  if (!(s[CD_MAX_STEP] >= 0)) bad_input("%s: %s", k[CD_MAX_STEP], "must be >= 0");
  if (fixed_dt != 0 && !(fixed_dt > 0 && fixed_dt < s[CD_T_END]))
    bad_input("%s: %s", "--fixed", "must be > 0 and below the end time");
  double points = s[CD_T_END] / s[CD_OUTPUT_STEP];    /* as config.check_output_grid */
  if (points < 2) bad_input("%s: %s", k[CD_T_END], "less than two output steps");
  if (points > 1e7) bad_input("%s: %s", k[CD_OUTPUT_STEP], "more than 1e7 output points up to the end time: a larger step");
}

/* the loaders' checks (model_checks.c): bounds of each value, then the relations between
 * keys; a refused value is one error line, a value outside a checked range one warning */
static int inside(const cd_bound *b, double v) {
  return (b->lo_open ? v > b->lo : v >= b->lo) && (b->hi_open ? v < b->hi : v <= b->hi);
}

/* the bounds of kind `warn`: a refusal exits, a warning is one line */
static void check_bounds(const inputs *in, int warn) {
  for (int i = 0; i < cd_nbounds; i++) {
    const cd_bound *b = cd_bounds + i;
    int param = b->kind == 0;
    double v = param ? in->params[b->index] : in->settings[b->index];
    if (b->warn != warn || inside(b, v)) continue;
    const char *key = param ? cd_param_names[b->index] : cd_setting_keys[b->index];
    const char *origin = param ? in->param_origin[b->index] : in->setting_origin[b->index];
    if (!origin) origin = "defaults";
    if (!warn) bad_value(origin, key, b->text, v, b->note);
    fprintf(stderr, "warning: %s: %s: %s (got %g)\n", origin, key, b->text, v);
  }
}

static void check_margins(const inputs *in) {
  if (cd_nmargins == 0) return;
  cd_int sz_arg, sz_res, sz_iw, sz_w;
  cd_margins_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  const double **arg = alloc(sz_arg + 1, sizeof *arg);
  double **res = alloc(sz_res + 1, sizeof *res);
  cd_int *iw = alloc(sz_iw + 1, sizeof *iw);
  double *w = alloc(sz_w + 1, sizeof *w), *m = alloc(cd_nmargins, sizeof *m);
  arg[0] = in->params;
  res[0] = m;
  cd_margins(arg, res, iw, w, 0);
  for (int i = 0; i < cd_nmargins; i++)
    if (!(m[i] > 0)) {
      const char *origin = "parameters";       /* the command line if it set a value read */
      for (int j = CD_MARGIN_READS - 1; j >= 0; j--) {
        int k = cd_margin_reads[i][j];
        if (k < 0 || !in->param_origin[k]) continue;
        if (!strcmp(in->param_origin[k], "command line") || !strcmp(origin, "parameters"))
          origin = in->param_origin[k];
      }
      /* several lines of the file may be involved: name the file */
      const char *colon = strcmp(origin, "command line") ? strrchr(origin, ':') : NULL;
      int len = colon ? (int)(colon - origin) : (int)strlen(origin);
      fprintf(stderr, "error: %.*s: %s: %s\n", len, origin, cd_margin_keys[i], cd_margin_reasons[i]);
      exit(EXIT_BAD_INPUT);
    }
  free(arg); free(res); free(iw); free(w); free(m);
}

/* every refusal (bounds, then relations) before any warning */
static void check_values(const inputs *in) {
  check_bounds(in, 0);
  check_margins(in);
  check_bounds(in, 1);
}

static int is_option(const char *a) {
  return !strcmp(a, "--params") || !strcmp(a, "--out") || !strcmp(a, "--fixed") ||
         !strcmp(a, "--output-step");
}

static const char *default_params(const char *argv0, char *buf, size_t n) {
  const char *slash = strrchr(argv0, '/');
  if (!slash) snprintf(buf, n, "parameters.txt");
  else snprintf(buf, n, "%.*s/parameters.txt", (int)(slash - argv0), argv0);
  return buf;
}

static double seconds_since(const struct timespec *t0) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double)(t.tv_sec - t0->tv_sec) + 1e-9 * (double)(t.tv_nsec - t0->tv_nsec);
}

int main(int argc, char **argv) {
  struct timespec started;
  clock_gettime(CLOCK_MONOTONIC, &started);
  char pbuf[4096];
  const char *params_file = default_params(argv[0], pbuf, sizeof pbuf), *out_dir = ".";
  double fixed_dt = 0, history_step = -1;
  inputs in;
  in.params = alloc(cd_np, sizeof(double));
  in.terminal = alloc(cd_nev, sizeof(int));
  memcpy(in.params, cd_param_defaults, cd_np * sizeof(double));
  memcpy(in.settings, cd_setting_defaults, sizeof in.settings);
  memcpy(in.terminal, cd_event_terminal, cd_nev * sizeof(int));
  in.param_origin = alloc(cd_np, sizeof(char *));
  for (int i = 0; i < CD_NSETTINGS; i++) in.setting_origin[i] = NULL;
  int first_override = argc;
  for (int i = 1; i < argc; i++) {
    const char *a = argv[i];
    if (!strcmp(a, "-h") || !strcmp(a, "--help")) { usage(stdout); return 0; }
    if (is_option(a)) {
      if (i + 1 >= argc) bad_input("%s: %s", a, "needs a value");
      const char *v = argv[++i];
      if (!strcmp(a, "--params")) params_file = v;
      else if (!strcmp(a, "--out")) out_dir = v;
      else if (!strcmp(a, "--output-step")) {
        char *end;
        history_step = strtod(v, &end);
        if (end == v || *end || !isfinite(history_step) || history_step < 0)
          bad_input("--output-step: %s: %s", v, "expected a step >= 0 (s)");
      } else {
        char *end;
        fixed_dt = strtod(v, &end);
        if (end == v || *end || !isfinite(fixed_dt) || fixed_dt <= 0)
          bad_input("--fixed: %s: %s", v, "expected a step > 0 (s)");
      }
    } else if (strchr(a, '=')) {
      if (first_override == argc) first_override = i;
    } else if (a[0] == '-') {
      bad_input("%s: %s", a, "unknown option (see --help)");
    } else {
      bad_input("%s: %s", a, "expected KEY=VALUE");
    }
  }
  read_parameters(&in, params_file);
  char **overrides = alloc(argc + 1, sizeof(char *));
  int n_overrides = 0;
  for (int i = first_override; i < argc; i++) {
    if (is_option(argv[i])) { i++; continue; }
    char buf[4096];
    snprintf(buf, sizeof buf, "%s", argv[i]);
    assign(&in, buf, "command line");
    overrides[n_overrides++] = argv[i];
  }
  check_settings(&in, fixed_dt);
  check_values(&in);
  make_dirs(out_dir);
  cd_options o = {0};
  o.t0 = 0;
  o.t_end = in.settings[CD_T_END];
  o.output_step = in.settings[CD_OUTPUT_STEP];
  o.rtol = in.settings[CD_RTOL];
  o.atol = in.settings[CD_ATOL];
  o.max_step = in.settings[CD_MAX_STEP];
  o.fixed_dt = fixed_dt;
  o.keep_every = cd_keep_every;
  o.terminal = in.terminal;
  o.max_steps = cd_step_budget(o.t_end - o.t0, o.output_step);
  cd_result r;
  int status = cd_simulate(in.params, &o, &r);
  if (status) {
    fprintf(stderr, "error: solver: %s failed at t = %.9g s: %s; state at t = %.9g s:",
            fixed_dt > 0 ? "fixed" : "idas-klu", r.t_fail, r.message, r.t_state);
    for (int i = 0; r.y_state && i < cd_nx + cd_nz && i < 12; i++)
      fprintf(stderr, "%s %s=%.6g", i ? "," : "", cd_unknown_names[i], r.y_state[i]);
    fputc('\n', stderr);
    cd_free(&r);
    return EXIT_SOLVER_FAILED;
  }
  long stride = history_stride(history_step, o.output_step, o.t_end);
  write_history(out_dir, &r, stride);
  cd_run_info run = {in.params, in.settings, params_file, n_overrides, overrides,
                     fixed_dt > 0 ? "fixed" : "idas-klu", o.rtol, o.atol, fixed_dt,
                     seconds_since(&started)};
  write_summary(out_dir, &r, &run);
  printf("%s: %s at t = %.6g s, %ld steps, %.3f s; wrote %s/history.csv (every %g s) and "
         "%s/summary.json\n", cd_model_name, r.end_event >= 0 ? cd_event_names[r.end_event] : "t_end",
         r.t[r.n_out - 1], r.steps, r.wall_s, out_dir, stride * o.output_step, out_dir);
  cd_free(&r);
  free(overrides);
  free(in.params);
  free(in.terminal);
  return 0;
}
