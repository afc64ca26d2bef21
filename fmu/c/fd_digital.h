/* flexdesign digital controller sample: what the FMU core (fd_core.c) and the standalone
 * controller library (flexdesign export-c, fdc_controller.c) both run at a sample.
 *
 * Included after the CasADi-generated C (fd_casadi.c), which defines casadi_real, casadi_int,
 * fd_start and fd_update; the including file defines FD_NZ, FD_NZ1, FD_SZ_ARG and FD_SZ_RES.
 * Plain C99: no allocation, no I/O, no global state -- every array belongs to the caller.
 *
 *   fd_start(m, z, p) -> z0                 the controller's state at its first sample
 *   fd_update(m, z, t_k, p) -> (z+, h, yd)  one sample: next state, held voltage, signals
 */
#ifndef FD_DIGITAL_H
#define FD_DIGITAL_H

#include <string.h>

typedef int (*fd_casadi_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

/* The work arrays of the generated functions (a view: the caller owns them). */
typedef struct {
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
} fd_work;

static void fd_eval(fd_work wk, fd_casadi_fn f, int n_in, const casadi_real* const in[],
                    int n_out, casadi_real* const out[]) {
  int i;
  for (i = 0; i < n_in; ++i) wk.arg[i] = in[i];
  for (i = 0; i < n_out; ++i) wk.res[i] = out[i];
  f(wk.arg, wk.res, wk.iw, wk.w, 0);
}

/* One sample at t_k from the measurement m: at the first sample (*started == 0) the state z
 * starts from m (fd_start), then fd_update writes the next state into z, the held values h and
 * the signals yd; zt is scratch of FD_NZ1 values. */
static void fd_digital_sample(fd_work wk, const casadi_real* m, casadi_real* z, casadi_real* zt,
                              int* started, const casadi_real* t_k, const casadi_real* p,
                              casadi_real* h, casadi_real* yd) {
  const casadi_real* in[4];
  casadi_real* out[3];
  if (!*started) {
    in[0] = m; in[1] = z; in[2] = p;
    out[0] = zt;
    fd_eval(wk, fd_start, 3, in, 1, out);
    memcpy(z, zt, FD_NZ1 * sizeof(casadi_real));
    *started = 1;
  }
  in[0] = m; in[1] = z; in[2] = t_k; in[3] = p;
  out[0] = zt; out[1] = h; out[2] = yd;
  fd_eval(wk, fd_update, 4, in, 3, out);
  memcpy(z, zt, FD_NZ1 * sizeof(casadi_real));
}

#endif
