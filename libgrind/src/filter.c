/*
 * filter.c -- the first-order output filter of paper §2.5 and its time constant (eq. 11).
 *
 * The z-buffer turns the wheel's passage over discrete segments into an excitation at the
 * cell frequency Vw/dy.  A first-order low-pass on every output removes it; eq. 11 asks
 * that Vw/dy be much greater than the highest machine resonance worth keeping, and we put
 * the cut-off at their geometric mean, as far (in decades) from both as possible.  The
 * filter is discretised exactly for a held input: y += (1 - exp(-dt/tau)) (x - y), so its
 * static gain is one and mean forces pass unchanged.
 */
#include "internal.h"

#include <math.h>

int grind_filter_tau_eq11(double vw, double dy, double keep_hz, double min_ratio,
                          double* tau_s, double* ratio) {
  if (!(vw > 0 && dy > 0 && keep_hz > 0 && min_ratio > 0) || !isfinite(vw) ||
      !isfinite(dy) || !isfinite(keep_hz))
    return GRIND_EINVAL;
  double f_cell = vw / dy;
  double fc = sqrt(f_cell * keep_hz);
  if (ratio) *ratio = f_cell / keep_hz;
  if (tau_s) *tau_s = 1.0 / (2 * M_PI * fc);
  return f_cell / keep_hz >= min_ratio ? GRIND_OK : GRIND_EINVAL;
}

void grind_filter_apply(const grind_model* m, grind_state* s) {
  const double a = m->filter_alpha;
  grind_output* y = &s->out;
  const grind_output* x = &s->raw;
  if (a >= 1) { /* filter off: pass the raw outputs through exactly */
    *y = *x;
    return;
  }
  y->fn_N += a * (x->fn_N - y->fn_N);
  y->ft_N += a * (x->ft_N - y->ft_N);
  y->fx_N += a * (x->fx_N - y->fx_N);
  y->fy_N += a * (x->fy_N - y->fy_N);
  y->fz_N += a * (x->fz_N - y->fz_N);
  y->torque_Nm += a * (x->torque_Nm - y->torque_Nm);
  y->mrr_m3_per_s += a * (x->mrr_m3_per_s - y->mrr_m3_per_s);
  y->contact_deflection_m += a * (x->contact_deflection_m - y->contact_deflection_m);
  y->engaged_cells = x->engaged_cells; /* a count, not a signal */
}

void grind_lowpass1(const double* x, double* y, int64_t n, double alpha, double* state) {
  const double keep = 1.0 - alpha;
  double v = *state;
  for (int64_t k = 0; k < n; k++) {
    v = alpha * x[k] + keep * v;
    y[k] = v;
  }
  *state = v;
}
