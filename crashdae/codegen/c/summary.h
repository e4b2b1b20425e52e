/* summary.json of a run (summary.c): the rules of model_run.c read off its outputs. */
#ifndef CRASHDAE_SUMMARY_H
#define CRASHDAE_SUMMARY_H

#include <stdio.h>

#include "crashdae_model.h"
#include "driver.h"

/* what a run was given: its values, settings, files, the command line's overrides */
typedef struct {
  const double *params;       /* cd_np values */
  const double *settings;     /* CD_NSETTINGS values */
  const char *params_file;
  int n_overrides;
  char **overrides;           /* KEY=VALUE as given */
  const char *solver;         /* "idas-klu" or "fixed" */
  double rtol, atol, fixed_dt;
  double wall_s;              /* the whole program's, to its summary */
} cd_run_info;

void cd_write_summary(FILE *f, const cd_result *r, const cd_run_info *run);

#endif
