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

#include "crashdae_model.h"
#include "driver.h"

#define EXIT_BAD_INPUT 2
#define EXIT_SOLVER_FAILED 3

static void usage(FILE *f) {
  fprintf(f, "usage: simulate [--params FILE] [--out DIR] [--fixed DT] [KEY=VALUE ...]\n"
             "  model: %s\n"
             "  --params FILE  parameter file (default: parameters.txt beside this program)\n"
             "  --out DIR      folder for history.csv and summary.json (default: .)\n"
             "  --fixed DT     fixed-step BDF2 with step DT (s) instead of adaptive IDAS + KLU\n"
             "  KEY=VALUE      override one parameter or run setting of the file\n", cd_model_name);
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

static void write_history(const char *dir, const cd_result *r) {
  char tmp[4096], final[4096];
  FILE *f = open_tmp(dir, "history.csv", tmp, final);
  setvbuf(f, NULL, _IOFBF, 1 << 20);                 /* rows go out in 1 MiB blocks */
  fprintf(f, "t_s");
  for (int j = 0; j < cd_nhist; j++) fprintf(f, ",%s", cd_history_names[j]);
  fprintf(f, "\r\n");
  char *line = alloc((size_t)(cd_nhist + 1) * 32 + 2, 1);
  for (long k = 0; k < r->n_out; k++) fwrite(line, 1, history_row(line, r, k), f);
  free(line);
  commit(f, tmp, final);
}

static void json_number(FILE *f, double v) {
  if (isfinite(v)) fprintf(f, "%.17g", v); else fprintf(f, "null");
}

/* recorded signal sig at time t, linear between output points (numpy's interp) */
/* the signal as the event at t is reached: inside the run linear through the last two
   output points at or before t, in the run's last interval linear between its two points
   (crashdae/analysis/summary.py: value_reaching) */
static int at_time(const cd_result *r, int sig, double t, double *value, double *time) {
  long n = r->n_out;
  if (n == 0) return 0;
  long k = 0;
  while (k < n - 1 && r->t[k + 1] <= t) k++;
  double xk = r->rec[k * cd_nrec + sig];
  if (k == n - 1 || r->t[k] == t || t < r->t[0]) *value = xk;
  else {
    long j = (k == n - 2 || k == 0) ? k + 1 : k - 1;
    double xj = r->rec[j * cd_nrec + sig];
    *value = xk + (xj - xk) / (r->t[j] - r->t[k]) * (t - r->t[k]);
  }
  *time = t;
  return 1;
}

/* value (and time) of one summary rule; returns 0 where the value is null */
static int rule_value(const cd_rule *q, const cd_result *r, double *value, double *time) {
  double t_cut = INFINITY;
  if (q->before >= 0) {
    int found = 0;
    for (int h = 0; h < r->n_hits; h++)
      if (r->hit_event[h] == q->before) { t_cut = r->hit_t[h]; found = 1; break; }
    if (q->kind == CD_EVENT_TIME) { *value = t_cut; *time = NAN; return found; }
    if (q->kind == CD_AT_EVENT) return found && at_time(r, q->signal, t_cut, value, time);
  }
  if (q->kind == CD_NULL || q->kind == CD_EVENT_TIME || q->kind == CD_AT_EVENT) return 0;
  long n = 0;
  while (n < r->n_out && r->t[n] <= t_cut + 1e-15) n++;
  if (n == 0) return 0;
  int sig = q->kind == CD_AT_MAX_OF ? q->of : q->signal;
  long best = 0;
  for (long k = 1; k < n; k++) {
    double v = r->rec[k * cd_nrec + sig], b = r->rec[best * cd_nrec + sig];
    if (q->kind == CD_MIN_REFINED || q->kind == CD_NEG_MIN ? v < b : v > b) best = k;
  }
  double x = r->rec[best * cd_nrec + q->signal];
  *value = x; *time = r->t[best];
  if (q->kind == CD_NEG_MIN) *value = -x;
  if (q->kind == CD_MIN_REFINED && best > 0 && best < n - 1) {
    /* the parabola through the three samples (crashdae/analysis/peaks.py) */
    double t0 = r->t[best - 1] - r->t[best], t2 = r->t[best + 1] - r->t[best];
    double x0 = r->rec[(best - 1) * cd_nrec + q->signal], x2 = r->rec[(best + 1) * cd_nrec + q->signal];
    double d0 = (x0 - x) / t0, d2 = (x2 - x) / t2;
    double c2 = (d2 - d0) / (t2 - t0), c1 = d0 - c2 * t0;
    if (c2 > 0) {
      double tv = -c1 / (2 * c2);
      if (fabs(tv) <= fmax(-t0, t2)) { *value = x + c1 * tv + c2 * tv * tv; *time = r->t[best] + tv; }
    }
  }
  return 1;
}

static void write_group(FILE *f, const cd_result *r, const char *group, int times,
                        const char *indent) {
  int first = 1;
  for (int i = 0; i < cd_nrules; i++) {
    const cd_rule *q = cd_rules + i;
    if (strcmp(times ? q->time_group : q->group, group)) continue;
    double v, t;
    int ok = rule_value(q, r, &v, &t);
    fprintf(f, "%s\n%s  \"%s\": ", first ? "" : ",", indent, q->key);
    if (ok) json_number(f, times ? t : v); else fprintf(f, "null");
    first = 0;
  }
}

/* the rules' groups in the order they name them; "a.b" is group b inside group a */
static void write_groups(FILE *f, const cd_result *r) {
  char done[64][128];
  int n_done = 0;
  for (int pass = 0; pass < 2; pass++)
    for (int i = 0; i < cd_nrules; i++) {
      const char *g = pass ? cd_rules[i].time_group : cd_rules[i].group;
      size_t len = strcspn(g, ".");
      int seen = !g[0] || len >= sizeof done[0];
      for (int k = 0; k < n_done && !seen; k++) seen = strlen(done[k]) == len && !strncmp(done[k], g, len);
      if (seen || n_done == 64) continue;
      memcpy(done[n_done], g, len);
      done[n_done++][len] = 0;
      fprintf(f, "  \"%.*s\": {", (int)len, g);
      if (!g[len]) write_group(f, r, g, pass, "  ");
      else {                                      /* its subgroups, in the rules' order */
        int n_sub = 0;
        for (int j = 0; j < cd_nrules; j++) {
          const char *h = pass ? cd_rules[j].time_group : cd_rules[j].group;
          if (strncmp(h, g, len) || h[len] != '.') continue;
          int first_of_h = 1;
          for (int k = 0; k < j && first_of_h; k++)
            first_of_h = strcmp(pass ? cd_rules[k].time_group : cd_rules[k].group, h) != 0;
          if (!first_of_h) continue;
          fprintf(f, "%s\n    \"%s\": {", n_sub++ ? "," : "", h + len + 1);
          write_group(f, r, h, pass, "    ");
          fprintf(f, "\n    }");
        }
      }
      fprintf(f, "\n  },\n");
    }
}

static void write_summary(const char *dir, const cd_result *r, const cd_options *o,
                          const char *params_file) {
  char tmp[4096], final[4096];
  FILE *f = open_tmp(dir, "summary.json", tmp, final);
  fprintf(f, "{\n  \"model\": \"%s\",\n", cd_model_name);
  fprintf(f, "  \"parameters_file\": \"%s\",\n", params_file);
  fprintf(f, "  \"end_reason\": \"%s\",\n", r->end_event >= 0 ? cd_event_names[r->end_event] : "t_end");
  fprintf(f, "  \"end_time_s\": "); json_number(f, r->t[r->n_out - 1]);
  fprintf(f, ",\n  \"events\": [");
  for (int h = 0; h < r->n_hits; h++) {
    fprintf(f, "%s\n    {\"name\": \"%s\", \"t_s\": ", h ? "," : "", cd_event_names[r->hit_event[h]]);
    json_number(f, r->hit_t[h]);
    fprintf(f, ", \"terminal\": %s}", r->hit_terminal[h] ? "true" : "false");
  }
  fprintf(f, "%s],\n", r->n_hits ? "\n  " : "");
  /* groups in the order the rules name them, then top-level values */
  write_groups(f, r);
  for (int i = 0; i < cd_nrules; i++) {
    if (cd_rules[i].group[0]) continue;
    double v, t;
    fprintf(f, "  \"%s\": ", cd_rules[i].key);
    if (rule_value(cd_rules + i, r, &v, &t)) json_number(f, v); else fprintf(f, "null");
    fprintf(f, ",\n");
  }
  fprintf(f, "  \"solver\": {\n    \"name\": \"%s\",\n", o->fixed_dt > 0 ? "fixed" : "idas-klu");
  if (o->fixed_dt > 0) { fprintf(f, "    \"dt_s\": "); json_number(f, o->fixed_dt); fprintf(f, ",\n"); }
  else fprintf(f, "    \"rtol\": %.17g,\n    \"atol\": %.17g,\n", o->rtol, o->atol);
  fprintf(f, "    \"steps\": %ld,\n    \"residual_evals\": %ld,\n    \"jacobian_evals\": %ld,\n"
             "    \"newton_iters\": %ld,\n    \"error_test_fails\": %ld,\n    \"newton_conv_fails\": %ld,\n"
             "    \"redone_chunks\": %ld,\n    \"wall_s\": %.6f\n  }\n}\n",
          r->steps, r->residual_evals, r->jacobian_evals, r->newton_iters, r->error_test_fails,
          r->newton_conv_fails, r->redone_chunks, r->wall_s);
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

static const char *default_params(const char *argv0, char *buf, size_t n) {
  const char *slash = strrchr(argv0, '/');
  if (!slash) snprintf(buf, n, "parameters.txt");
  else snprintf(buf, n, "%.*s/parameters.txt", (int)(slash - argv0), argv0);
  return buf;
}

int main(int argc, char **argv) {
  char pbuf[4096];
  const char *params_file = default_params(argv[0], pbuf, sizeof pbuf), *out_dir = ".";
  double fixed_dt = 0;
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
    if (!strcmp(a, "--params") || !strcmp(a, "--out") || !strcmp(a, "--fixed")) {
      if (i + 1 >= argc) bad_input("%s: %s", a, "needs a value");
      const char *v = argv[++i];
      if (!strcmp(a, "--params")) params_file = v;
      else if (!strcmp(a, "--out")) out_dir = v;
      else {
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
  for (int i = first_override; i < argc; i++) {
    if (!strcmp(argv[i], "--params") || !strcmp(argv[i], "--out") || !strcmp(argv[i], "--fixed")) { i++; continue; }
    char buf[4096];
    snprintf(buf, sizeof buf, "%s", argv[i]);
    assign(&in, buf, "command line");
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
  write_history(out_dir, &r);
  write_summary(out_dir, &r, &o, params_file);
  printf("%s: %s at t = %.6g s, %ld steps, %.3f s; wrote %s/history.csv and %s/summary.json\n",
         cd_model_name, r.end_event >= 0 ? cd_event_names[r.end_event] : "t_end",
         r.t[r.n_out - 1], r.steps, r.wall_s, out_dir, out_dir);
  cd_free(&r);
  free(in.params);
  free(in.terminal);
  return 0;
}
