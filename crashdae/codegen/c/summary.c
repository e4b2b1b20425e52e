/* summary.json of a run, read off its recorded outputs by the summary rules of
 * model_run.c: the same table and the same readings as crashdae's Python
 * (crashdae/analysis/summary.py), so both write one schema.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "crashdae_model.h"
#include "summary.h"

#define CD_SETTLED_WINDOW_S cd_settled_window_s
#define CD_SETTLED_REL cd_settled_rel

/* what a rule reads to: nothing (null), a number, a truth value, or text (JSON) */
enum { V_NULL, V_NUMBER, V_BOOL, V_TEXT };
typedef struct { int type; double v, t; int has_t; } value;

static void *need(void *p) {
  if (!p) { fputs("error: summary: out of memory\n", stderr); exit(3); }
  return p;
}

static double x_at(const cd_result *r, long k, int sig) { return r->rec[k * cd_nrec + sig]; }

/* time of event `before`, or INFINITY when it did not occur (*found 0) */
static double event_time(const cd_result *r, int event, int *found) {
  *found = 0;
  for (int h = 0; event >= 0 && h < r->n_hits; h++)
    if (r->hit_event[h] == event) { *found = 1; return r->hit_t[h]; }
  return INFINITY;
}

/* the signal as the event at t is reached: inside the run linear through the last two
   output points at or before t, in the run's last interval linear between its two points
   (crashdae/analysis/summary.py: value_reaching) */
static double at_time(const cd_result *r, int sig, double t) {
  long n = r->n_out, k = 0;
  while (k < n - 1 && r->t[k + 1] <= t) k++;
  double xk = x_at(r, k, sig);
  if (k == n - 1 || r->t[k] == t || t < r->t[0]) return xk;
  long j = (k == n - 2 || k == 0) ? k + 1 : k - 1;
  return xk + (x_at(r, j, sig) - xk) / (r->t[j] - r->t[k]) * (t - r->t[k]);
}

/* the minimum of x[0..n) and its time, parabola-refined (crashdae/analysis/peaks.py) */
static value negative_peak(const double *t, const double *x, long stride, long n) {
  long best = 0;
  for (long k = 1; k < n; k++) if (x[k * stride] < x[best * stride]) best = k;
  value out = {V_NUMBER, x[best * stride], t[best], 1};
  if (best > 0 && best < n - 1) {
    double t0 = t[best - 1] - t[best], t2 = t[best + 1] - t[best], xb = x[best * stride];
    double d0 = (x[(best - 1) * stride] - xb) / t0, d2 = (x[(best + 1) * stride] - xb) / t2;
    double c2 = (d2 - d0) / (t2 - t0), c1 = d0 - c2 * t0;
    if (c2 > 0) {
      double tv = -c1 / (2 * c2);
      if (fabs(tv) <= fmax(-t0, t2)) { out.v = xb + c1 * tv + c2 * tv * tv; out.t = t[best] + tv; }
    }
  }
  return out;
}

/* output points with t <= t_cut */
static long points_to(const cd_result *r, double t_cut) {
  long n = 0;
  while (n < r->n_out && r->t[n] <= t_cut + 1e-15) n++;
  return n;
}

/* the first seven kinds: a result (crashdae/analysis/summary.py: rule_value) */
static value result_value(const cd_rule *q, const cd_result *r) {
  value none = {V_NULL, 0, 0, 0};
  int found;
  double t_cut = event_time(r, q->before, &found);
  if (q->kind == CD_NULL || (q->before >= 0 && !found &&
      (q->kind == CD_EVENT_TIME || q->kind == CD_AT_EVENT || q->level != 0))) return none;
  if (q->kind == CD_EVENT_TIME) return (value){V_NUMBER, t_cut, 0, 0};
  if (q->kind == CD_AT_EVENT) return (value){V_NUMBER, at_time(r, q->signal, t_cut), t_cut, 1};
  long n = points_to(r, t_cut + q->level);
  if (n == 0) return none;
  if (q->kind == CD_MIN_REFINED) return negative_peak(r->t, r->rec + q->signal, cd_nrec, n);
  int sig = q->kind == CD_AT_MAX_OF ? q->of : q->signal;
  long best = 0;
  for (long k = 1; k < n; k++)
    if (q->kind == CD_NEG_MIN ? x_at(r, k, sig) < x_at(r, best, sig)
                              : x_at(r, k, sig) > x_at(r, best, sig)) best = k;
  double x = x_at(r, best, q->signal);
  return (value){V_NUMBER, q->kind == CD_NEG_MIN ? -x : x, r->t[best], 1};
}

/* ---- the CFC filter (crashdae/analysis/filters.py: SAE J211-1) ------------------------ */
static int by_value(const void *a, const void *b) {
  double x = *(const double *)a, y = *(const double *)b;
  return (x > y) - (x < y);
}

/* y[i] = b0 x[i] + b1 x[i-1] + b2 x[i-2] - a1 y[i-1] - a2 y[i-2], from the steady state of
   x[0] held before the first sample */
static void two_pole(const double b[3], const double a[3], const double *x, double *y, long n) {
  double x1 = x[0], x2 = x[0], y1 = x[0] * (b[0] + b[1] + b[2]) / (a[0] + a[1] + a[2]), y2 = y1;
  for (long i = 0; i < n; i++) {
    y[i] = b[0] * x[i] + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2;
    x2 = x1; x1 = x[i]; y2 = y1; y1 = y[i];
  }
}

static void reverse(double *x, long n) {
  for (long i = 0, j = n - 1; i < j; i++, j--) { double s = x[i]; x[i] = x[j]; x[j] = s; }
}

/* the signal filtered with CFC `cfc` on a uniform grid of the median step, its negative
   peak up to t_cut; null where the grid is too coarse for the class */
static value filtered_peak(const cd_result *r, int sig, double cfc, double t_cut) {
  value none = {V_NULL, 0, 0, 0};
  long n = r->n_out;
  if (n < 3) return none;
  double *d = need(malloc((n - 1) * sizeof *d));
  for (long k = 0; k < n - 1; k++) d[k] = r->t[k + 1] - r->t[k];
  qsort(d, n - 1, sizeof *d, by_value);
  double dt = (n - 1) % 2 ? d[(n - 1) / 2] : (d[(n - 1) / 2 - 1] + d[(n - 1) / 2]) / 2;
  free(d);
  if (!(10 * cfc * 2.0775 * dt < 1)) return none;
  long m = (long)ceil((r->t[n - 1] + dt / 2 - r->t[0]) / dt), j = 0;
  double *tu = need(malloc(m * sizeof *tu)), *xu = need(malloc(m * sizeof *xu)),
         *y = need(malloc(m * sizeof *y));
  for (long i = 0; i < m; i++) {            /* numpy's arange and interp */
    tu[i] = r->t[0] + i * dt;
    while (j < n - 2 && r->t[j + 1] <= tu[i]) j++;
    if (tu[i] >= r->t[n - 1]) xu[i] = x_at(r, n - 1, sig);
    else if (tu[i] <= r->t[0]) xu[i] = x_at(r, 0, sig);
    else {
      double s = (x_at(r, j + 1, sig) - x_at(r, j, sig)) / (r->t[j + 1] - r->t[j]);
      xu[i] = s * (tu[i] - r->t[j]) + x_at(r, j, sig);
    }
  }
  double wd = 2 * M_PI * cfc * 2.0775, wa = tan(wd * dt / 2), den = 1 + sqrt(2) * wa + wa * wa;
  double a0 = wa * wa / den, b1 = -2 * (wa * wa - 1) / den, b2 = (-1 + sqrt(2) * wa - wa * wa) / den;
  double bb[3] = {a0, 2 * a0, a0}, aa[3] = {1.0, -b1, -b2};
  two_pole(bb, aa, xu, y, m);
  reverse(y, m);
  two_pole(bb, aa, y, xu, m);
  reverse(xu, m);
  long k = 0;
  while (k < m && tu[k] <= t_cut + 1e-15) k++;
  value out = k ? negative_peak(tu, xu, 1, k) : none;
  free(tu); free(xu); free(y);
  return out;
}

/* total (longest = 0) or longest continuous time with |x| > level, crossings linear
   between samples (crashdae/analysis/tolerance.py: time_above) */
static double time_beyond(const cd_result *r, int sig, double level, int longest) {
  double total = 0, most = 0, start = r->t[0];
  for (long k = 0; k < r->n_out; k++) {
    double above = fabs(x_at(r, k, sig)) - level;
    int inside = above > 0, was = k > 0 && fabs(x_at(r, k - 1, sig)) - level > 0;
    if (k == 0 || inside == was) continue;
    double prev = fabs(x_at(r, k - 1, sig)) - level;
    double c = r->t[k - 1] + (r->t[k] - r->t[k - 1]) * prev / (prev - above);
    if (inside) start = c;
    else { total += c - start; most = fmax(most, c - start); }
  }
  if (r->n_out && fabs(x_at(r, r->n_out - 1, sig)) - level > 0) {
    double span = r->t[r->n_out - 1] - start;
    total += span; most = fmax(most, span);
  }
  return longest ? most : total;
}

/* on the cut (the window's minimum is its last sample), then the first local minimum
   after it (crashdae/analysis/summary.py: _cut_reading) */
static value cut_reading(const cd_rule *q, const cd_result *r) {
  value none = {V_NULL, 0, 0, 0};
  int found;
  double t_cut = event_time(r, q->before, &found);
  long n = points_to(r, t_cut), last = n - 1, best = 0;
  if (!found || n == 0) return none;
  for (long k = 1; k < n; k++) if (x_at(r, k, q->signal) < x_at(r, best, q->signal)) best = k;
  int on_cut = best == last;
  if (q->kind == CD_ON_CUT) return (value){V_BOOL, on_cut, 0, 0};
  for (long k = last + 1; on_cut && k < r->n_out - 1; k++)
    if (x_at(r, k, q->signal) <= x_at(r, k - 1, q->signal) &&
        x_at(r, k, q->signal) <= x_at(r, k + 1, q->signal))
      return (value){V_NUMBER, q->kind == CD_OWN_PEAK ? x_at(r, k, q->signal) : r->t[k], 0, 0};
  return none;
}

static int still_rising(const cd_result *r, int sig) {
  long n = r->n_out;
  double top = -INFINITY, earlier = -INFINITY;
  int any = 0;
  for (long k = 0; k < n; k++) {
    double x = x_at(r, k, sig);
    top = fmax(top, x);
    if (r->t[k] <= r->t[n - 1] - CD_SETTLED_WINDOW_S) { earlier = fmax(earlier, x); any = 1; }
  }
  return !any || top - earlier > CD_SETTLED_REL * fmax(fabs(top), 1e-300);
}

/* the further readings (core/plan.py: FILTERED_MIN on); `found` the values so far */
static value reading_value(const cd_rule *q, const cd_result *r, const cd_run_info *run,
                           const value *found) {
  value none = {V_NULL, 0, 0, 0};
  long n = r->n_out;
  int sig = q->signal, ok;
  switch (q->kind) {
  case CD_FILTERED_MIN: return filtered_peak(r, sig, q->level, event_time(r, q->before, &ok));
  case CD_AT_START: return (value){V_NUMBER, x_at(r, 0, sig), 0, 0};
  case CD_AT_END: return (value){V_NUMBER, x_at(r, n - 1, sig), 0, 0};
  case CD_MAX_DRIFT: {
    double most = 0, ref = x_at(r, 0, q->of);
    for (long k = 0; k < n; k++) most = fmax(most, fabs((x_at(r, k, sig) - x_at(r, 0, sig)) / ref));
    return (value){V_NUMBER, most, 0, 0};
  }
  case CD_TIME_OF_MAX: {
    long best = 0;
    for (long k = 1; k < n; k++) if (x_at(r, k, sig) > x_at(r, best, sig)) best = k;
    return (value){V_NUMBER, r->t[best], 0, 0};
  }
  case CD_TIME_BEYOND: case CD_LONGEST_BEYOND:
    return (value){V_NUMBER, time_beyond(r, sig, q->level, q->kind == CD_LONGEST_BEYOND), 0, 0};
  case CD_AT_MOST: case CD_AT_LEAST: case CD_BELOW: {
    value v = found[q->of];
    if (v.type != V_NUMBER) return none;
    int holds = q->kind == CD_AT_MOST ? v.v <= q->level : q->kind == CD_AT_LEAST ? v.v >= q->level
                                                                                 : v.v < q->level;
    return (value){V_BOOL, holds, 0, 0};
  }
  case CD_CONSTANT: return (value){V_NUMBER, q->level, 0, 0};
  case CD_ON_CUT: case CD_OWN_PEAK: case CD_OWN_PEAK_TIME: return cut_reading(q, r);
  case CD_STILL_RISING: return (value){V_BOOL, still_rising(r, sig), 0, 0};
  case CD_PARAMETER: return (value){V_NUMBER, run->params[sig], 0, 0};
  case CD_SETTING: return (value){V_NUMBER, run->settings[(int)q->level], 0, 0};
  case CD_TEXT: case CD_OVERRIDES: case CD_PARAMETERS_FILE: return (value){V_TEXT, 0, 0, 0};
  }
  return none;
}

/* ---- JSON --------------------------------------------------------------------------- */
static void json_number(FILE *f, double v) {
  if (isfinite(v)) fprintf(f, "%.17g", v); else fputs("null", f);
}

static void json_string(FILE *f, const char *s) {
  fputc('"', f);
  for (; *s; s++) {
    if (*s == '"' || *s == '\\') fprintf(f, "\\%c", *s);
    else if ((unsigned char)*s < 0x20) fprintf(f, "\\u%04x", *s);
    else fputc(*s, f);
  }
  fputc('"', f);
}

static void write_value(FILE *f, const cd_rule *q, value v, int time, const cd_run_info *run) {
  if (v.type == V_TEXT && q->kind == CD_PARAMETERS_FILE) json_string(f, run->params_file);
  else if (v.type == V_TEXT && q->kind == CD_OVERRIDES) {   /* the export's, then ours */
    size_t len = strlen(q->text);
    int empty = strspn(q->text + 1, " ") + 2 >= len;
    fprintf(f, "%.*s", (int)len - 1, q->text);
    for (int i = 0; i < run->n_overrides; i++) {
      fputs(empty && i == 0 ? "" : ", ", f);
      json_string(f, run->overrides[i]);
    }
    fputc(']', f);
  } else if (v.type == V_TEXT) fputs(q->text, f);
  else if (v.type == V_BOOL) fputs(v.v ? "true" : "false", f);
  else if (v.type == V_NUMBER && (!time || v.has_t)) json_number(f, time ? v.t : v.v);
  else fputs("null", f);
}

/* the summary as a tree: groups (dotted paths of the rules, in the order they first
   appear, as Python's dicts) and leaves (a rule's value, or its time) */
typedef struct { int parent, rule, time, list; const char *name; size_t len; } node;
typedef struct { node *n; int count; } tree;

static int child(tree *tr, int parent, const char *name, size_t len, int rule, int time) {
  for (int i = 0; rule < 0 && i < tr->count; i++)
    if (tr->n[i].parent == parent && tr->n[i].rule < 0 && tr->n[i].len == len &&
        !strncmp(tr->n[i].name, name, len)) return i;
  tr->n[tr->count] = (node){parent, rule, time, 0, name, len};
  return tr->count++;
}

static int group_node(tree *tr, const char *path) {
  int at = -1;
  while (*path) {
    size_t len = strcspn(path, ".");
    at = child(tr, at, path, len, -1, 0);
    path += len + (path[len] == '.');
  }
  return at;
}

static void write_node(FILE *f, const tree *tr, int at, int depth, const value *vals,
                       const cd_run_info *run) {
  int first = 1, list = at >= 0 && tr->n[at].list;
  fputs(list ? "[" : "{", f);
  for (int i = 0; i < tr->count; i++) {
    const node *c = tr->n + i;
    if (c->parent != at) continue;
    if (list && !(vals[c->rule].type == V_BOOL && vals[c->rule].v)) continue;
    fprintf(f, "%s\n%*s", first ? "" : ",", 2 * depth + 2, "");
    first = 0;
    if (list) { json_string(f, cd_rules[c->rule].key); continue; }
    fprintf(f, "\"%.*s\": ", (int)c->len, c->name);
    if (c->rule >= 0) write_value(f, cd_rules + c->rule, vals[c->rule], c->time, run);
    else write_node(f, tr, i, depth + 1, vals, run);
  }
  if (!first) fprintf(f, "\n%*s", 2 * depth, "");
  fputs(list ? "]" : "}", f);
}

void cd_write_summary(FILE *f, const cd_result *r, const cd_run_info *run) {
  value *vals = need(calloc(cd_nrules + 1, sizeof *vals));
  tree tr = {need(calloc(8 * cd_nrules + 16, sizeof(node))), 0};
  for (int i = 0; i < cd_nrules; i++) {
    const cd_rule *q = cd_rules + i;
    vals[i] = q->kind <= CD_AT_EVENT ? result_value(q, r) : reading_value(q, r, run, vals);
    int g = group_node(&tr, q->group);
    if (q->kind == CD_STILL_RISING) tr.n[g].list = 1;
    child(&tr, g, q->key, strlen(q->key), i, 0);
    if (q->time_group[0]) child(&tr, group_node(&tr, q->time_group), q->key, strlen(q->key), i, 1);
  }
  fprintf(f, "{\n  \"model\": ");
  json_string(f, cd_model_name);
  for (int i = 0; i < tr.count; i++) {
    if (tr.n[i].parent != -1) continue;
    fprintf(f, ",\n  \"%.*s\": ", (int)tr.n[i].len, tr.n[i].name);
    if (tr.n[i].rule >= 0) write_value(f, cd_rules + tr.n[i].rule, vals[tr.n[i].rule], tr.n[i].time, run);
    else write_node(f, &tr, i, 1, vals, run);
  }
  fprintf(f, ",\n  \"end_reason\": \"%s\",\n  \"end_time_s\": ",
          r->end_event >= 0 ? cd_event_names[r->end_event] : "t_end");
  json_number(f, r->t[r->n_out - 1]);
  fprintf(f, ",\n  \"events\": [");
  for (int h = 0; h < r->n_hits; h++) {
    fprintf(f, "%s\n    {\"name\": \"%s\", \"t_s\": ", h ? "," : "", cd_event_names[r->hit_event[h]]);
    json_number(f, r->hit_t[h]);
    fprintf(f, ", \"terminal\": %s}", r->hit_terminal[h] ? "true" : "false");
  }
  fprintf(f, "%s],\n  \"solver\": {\n    \"name\": \"%s\",\n", r->n_hits ? "\n  " : "", run->solver);
  if (run->fixed_dt > 0) { fprintf(f, "    \"dt_s\": "); json_number(f, run->fixed_dt); fprintf(f, ",\n"); }
  fprintf(f, "    \"rtol\": %.17g,\n    \"atol\": %.17g,\n", run->rtol, run->atol);
  fprintf(f, "    \"steps\": %ld,\n    \"residual_evals\": %ld,\n    \"jacobian_evals\": %ld,\n"
             "    \"newton_iters\": %ld,\n    \"error_test_fails\": %ld,\n    \"newton_conv_fails\": %ld,\n"
             "    \"redone_chunks\": %ld,\n    \"solver_wall_s\": %.6f,\n    \"wall_s\": %.6f\n  }\n}\n",
          r->steps, r->residual_evals, r->jacobian_evals, r->newton_iters, r->error_test_fails,
          r->newton_conv_fails, r->redone_chunks, r->wall_s, run->wall_s);
  free(vals);
  free(tr.n);
}
