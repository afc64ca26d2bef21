/* Replay of an input trace through the standalone controller (flexdesign export-c).
 *
 *   replay [TRACE [OUT]]      (default trace.csv and outputs.csv)
 *
 * TRACE: a CSV file with a header line and one row per sample, the readings in the order of
 * fdc_input (fdc_reading_names).  OUT: one row per sample: the sample index, the voltage, the
 * law's signals (fdc_signal_names), with enough digits to read every value back exactly.  With
 * FDC_CYCLES defined (the Cortex-M build) it also counts the SysTick ticks of the worst step.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fdc_controller.h"

#if FDC_SINGLE
#define FDC_FMT "%.9g"
#else
#define FDC_FMT "%.17g"
#endif

#ifdef FDC_CYCLES
/* ARMv7-M SysTick, counting down from its reload value at the processor clock */
#define SYST_CSR (*(volatile unsigned int*)0xE000E010u)
#define SYST_RVR (*(volatile unsigned int*)0xE000E014u)
#define SYST_CVR (*(volatile unsigned int*)0xE000E018u)
#endif

static fdc_controller controller; /* the one instance: static storage, no allocation */

static int parse_row(char* line, double* v, int n) {
  int i;
  char* s = line;
  for (i = 0; i < n; ++i) {
    char* end;
    v[i] = strtod(s, &end);
    if (end == s) return 0;
    s = end;
    while (*s == ',' || *s == ' ' || *s == '\t') ++s;
  }
  return 1;
}

int main(int argc, char** argv) {
  const char* trace = argc > 1 ? argv[1] : "trace.csv";
  const char* outputs = argc > 2 ? argv[2] : "outputs.csv";
  char line[1024];
  double v[FDC_NR1];
  long k = 0;
  int i, status;
  FILE* fin = fopen(trace, "r");
  FILE* fout;
#ifdef FDC_CYCLES
  unsigned int worst = 0, total_lo = 0;
  SYST_RVR = 0x00FFFFFFu;
  SYST_CVR = 0;
  SYST_CSR = 5u; /* enable, processor clock, no interrupt */
#endif
  if (!fin) {
    fprintf(stderr, "replay: cannot open %s\n", trace);
    return 2;
  }
  fout = fopen(outputs, "w");
  if (!fout) {
    fprintf(stderr, "replay: cannot write %s\n", outputs);
    return 2;
  }
  if (fdc_init(&controller, 0) != 0) {
    fprintf(stderr, "replay: the default parameters are out of range\n");
    return 2;
  }
  if (!fgets(line, sizeof(line), fin)) return 2; /* header */
  fprintf(fout, "k,u_drive");
  for (i = 0; i < FDC_NYD; ++i) fprintf(fout, ",%s", fdc_signal_names[i]);
  fprintf(fout, "\n");
  while (fgets(line, sizeof(line), fin)) {
    fdc_input in;
    fdc_real u;
    const fdc_real* y;
    if (!parse_row(line, v, FDC_NR)) {
      fprintf(stderr, "replay: %s: row %ld: expected %d numbers\n", trace, k + 2, FDC_NR);
      return 2;
    }
    fdc_input_from(v, &in);
#ifdef FDC_CYCLES
    {
      unsigned int a = SYST_CVR, b, d;
      status = fdc_step(&controller, &in, &u);
      b = SYST_CVR;
      d = (a - b) & 0x00FFFFFFu;
      if (d > worst) worst = d;
      total_lo += d;
    }
#else
    status = fdc_step(&controller, &in, &u);
#endif
    if (status != FDC_OK) {
      fprintf(stderr, "replay: sample %ld: the controller's state is not finite\n", k);
      return 1;
    }
    y = fdc_signals(&controller);
    fprintf(fout, "%ld," FDC_FMT, k, (double)u);
    for (i = 0; i < FDC_NYD; ++i) fprintf(fout, "," FDC_FMT, (double)y[i]);
    fprintf(fout, "\n");
    ++k;
  }
  fclose(fin);
  fclose(fout);
#ifdef FDC_CYCLES
  printf("steps %ld worst_ticks %u total_ticks %u\n", k, worst, total_lo);
#endif
  return 0;
}
