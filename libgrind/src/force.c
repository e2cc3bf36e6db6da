/*
 * force.c -- from removed volumes to forces (paper §2.1 eqs. 1-5, §2.3 eq. 7).
 *
 * Mesh independence.  Read literally per volume element, eqs. 4-5 give a force that grows
 * as the mesh is refined: with Ec = K (MRR_i/Vs)^-n per element, N elements of MRR/N each
 * give N^n times the force of one.  The paper's own static law, eq. 13, uses the chip
 * thickness of the whole contact, h = Q'/Vs with Q' = MRR per unit wheel width (Malkin's
 * equivalent chip thickness, the "a Vw / Vs" of eq. 13).  We therefore evaluate eqs. 4-5
 * per traverse strip of width dx (one z-buffer column): its removal rate MRR_j = dV_j/dt
 * (eq. 2) gives h_j = MRR_j / (dx Vs), Ec_j = K (h_j/h_ref)^-n (eq. 3, 5), and its normal
 * force fn_j = Ec_j MRR_j / Vs (eq. 1).  The local force of each volume element of the
 * strip is Ec_j dV_i / (Vs dt): the strip's specific energy, shared by its elements, and
 * projected at the angle of its element (eq. 7).  The sum over strips tends to the
 * integral over the wheel width of K h(x)^eps h_ref^n dx, so refining dx, dy or dt does not
 * change it; in the static case it is exactly eq. 13, Fn = K b (Vw a / Vs)^eps.
 *
 * Energy scale.  ec_factor multiplies Ec (eq. 1's Ec, eq. 5's K) for the whole step: the
 * grit noise of grind/effect.h's sees hooks.  The product ec_scale * ec_factor is formed
 * once, so a factor of exactly 1 gives the model's own numbers bit for bit.
 *
 * Frames.  Process frame: fn = sum of the local normal forces (along each element's
 * radius), ft = sum of the local tangential ones (along the cutting velocity), ft = fn/mu
 * (eqs. 15-16 identify mu = Fn/Ft; docs/model.md).  Machine frame: each element's
 * pair rotated by its contact angle beta onto Y and Z (eq. 7), as the force that the
 * workpiece exerts on the wheel; beta > 0 ahead of the lowest point towards +Y.
 */
#include "internal.h"

#include <math.h>
#include <string.h>

double grind_force_eval(const grind_model* m, const grind_state* s, const grind_footprint* fp,
                        double omega, double ec_factor, grind_output* out, double* dfn_dlift) {
  const double vs = omega * m->radius_m;          /* wheel peripheral speed */
  const double dt = m->cfg.dt_s, dx = m->cfg.dx_m, area = dx * m->cfg.dy_m;
  const double inv_mu = 1.0 / m->cfg.mu, spin = (double)m->cfg.wheel_spin;
  const double ec_scale = m->ec_scale * ec_factor;       /* exactly m->ec_scale for 1 */
  double fn = 0, ft = 0, fy = 0, fz = 0, dv = 0, cells = 0, dfn = 0;
  /* A strip whose sums equal the previous strip's (bit for bit) has its forces too: on a
   * surface that is uniform across X, as a flat or a wavy workpiece under the cylindrical
   * wheel is, the strip law (a pow per strip) runs once per step instead of once per
   * column.  The sums below add the same terms in the same order either way. */
  double pv = -1, psin = 0, pcos = 0, pcells = 0;
  double fn_j = 0, ft_j = 0, fy_j = 0, fz_j = 0, dfn_j = 0;
  for (int ix = fp->ix0; ix < fp->ix1; ix++) {
    double v = s->strip_dv[ix];
    if (!(v > 0)) continue;
    const double ssin = s->strip_sin[ix], scos = s->strip_cos[ix], nc = s->strip_cells[ix];
    if (v != pv || ssin != psin || scos != pcos || nc != pcells) {
      double h = v / (dx * dt * vs);                       /* eq. 4, per strip */
      fn_j = ec_scale * pow(h, m->eps) * dx;               /* eqs. 1, 3, 5: Ec MRR / Vs */
      ft_j = fn_j * inv_mu;
      double sum_dz = v / area;
      double sb = ssin / sum_dz, cb = scos / sum_dz;       /* eq. 7 */
      fy_j = -fn_j * sb - spin * ft_j * cb;
      fz_j = fn_j * cb - spin * ft_j * sb;
      dfn_j = m->eps * fn_j / v * nc * area;               /* -d fn_j / d lift */
      pv = v;
      psin = ssin;
      pcos = scos;
      pcells = nc;
    }
    fn += fn_j;
    ft += ft_j;
    fy += fy_j;
    fz += fz_j;
    dv += v;
    cells += nc;
    dfn -= dfn_j;
  }
  memset(out, 0, sizeof *out);
  out->fn_N = fn;
  out->ft_N = ft;
  out->fx_N = 0;
  out->fy_N = fy;
  out->fz_N = fz;
  out->torque_Nm = ft * m->radius_m;
  out->mrr_m3_per_s = dv / dt;                             /* eq. 2 */
  out->engaged_cells = cells;
  if (dfn_dlift) *dfn_dlift = dfn;
  return fn;
}
