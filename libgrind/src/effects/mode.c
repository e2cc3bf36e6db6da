/*
 * mode.c -- an extra radial (Z, infeed) structural mode, the machine's static stiffness kept.
 *
 * The paper identifies the machine's relative compliance by hammer tests at the wheel
 * hub in Y and Z, a modal model plus a residual compliance for the modes left out
 * (§2.5), with a static stiffness of 30 N/um (§4).  A mode the identification missed (a
 * wheelhead mode on its slide, say) must not change that measured static stiffness: it is
 * in series with the machine, their compliances add, so the rest of the machine is
 * stiffer than identified.  With the mode's modal stiffness k (static compliance 1/k) and
 * the machine's static Z compliance G_zz (grind_dyn_static_compliance), the existing
 * structure's Z compliance is scaled by
 *     factor = (G_zz - 1/k) / G_zz,   so that   factor G_zz + 1/k = G_zz,
 * which needs 1/k < G_zz (a mode softer than the whole machine is refused).  The scaling
 * is the congruence S H S, S = diag(1, sqrt(factor)), of every part of the modal model,
 * which keeps each part symmetric positive semi-definite and the Y compliance as it was:
 *   - a residue R: R_zz * factor, R_yz and R_zy * sqrt(factor), R_yy unchanged;
 *   - a mass mode (R = e e^T / m, e its unit direction): direction S e / |S e| and mass
 *     m / |S e|^2, so a mode along Z keeps its direction with mass / factor (stiffness
 *     k_r / factor) and a mode along Y is unchanged;
 *   - the residual D: D_zz * factor, D_yz and D_zy * sqrt(factor).
 * Frequencies and damping ratios are kept.  The extra mode is a mass mode along Z,
 * dir (0, 1), of the wheel (the wheelhead; the body only names it: both bodies enter the
 * relative compliance alike, grind/dynamics.h), at f_Hz with damping zeta and modal mass
 * m = k / (2 pi f)^2:
 *     H_zz(s) = factor H_zz,machine(s) + (1/m) / (s^2 + 2 zeta w s + w^2),   w = 2 pi f.
 * Applied once, when the loop's structure is made (the structure hook); the step only
 * sees the structure that results.  A rigid machine (no structure) and dense or sparse
 * state-space machines (no modes to scale) are refused.
 */
#include <math.h>

#include "grind/effect.h"
#include "internal.h"

enum { F, ZETA, K };

static const grind_effect_param params[] = {
    [F] = {"f_Hz", "Hz", 1, 0, 1e5, 1, 0, 170.0, "the extra mode's natural frequency"},
    [ZETA] = {"zeta", "1", 1, 0, 10, 0, 0, 0.02, "its damping ratio"},
    [K] = {"k_N_per_um", "N/um", 1e6, 0, 1e6, 1, 0, 90.0,
           "its modal stiffness (static compliance 1/k); must be stiffer than the machine"},
};

static int structure(const double* p, grind_dyn_spec* spec, grind_dyn_mode* room, int room_n,
                     char* err, size_t errsz) {
  const double k = p[K], w = 2.0 * M_PI * p[F];
  if (!spec)
    return grind_fail(err, errsz, GRIND_EINVAL,
                      "effects.mode: the machine is rigid (no structure): the extra mode is "
                      "added in series with a machine's structure, so it needs a machine file "
                      "(machine.file, --machine) of modes");
  if (spec->kind != GRIND_DYN_MODAL)
    return grind_fail(err, errsz, GRIND_EINVAL,
                      "effects.mode: the machine is a %s state-space model (A, B, C, D): the "
                      "extra mode scales a modal machine's modes and residual; allowed: a "
                      "modal machine file ([[mode]] lists and a residual)",
                      spec->kind == GRIND_DYN_DENSE ? "dense" : "sparse");
  /* a machine the library refuses anyway: its own message (naming the mode, the matrix) */
  int rc = grind_dyn_validate(spec, err, errsz);
  if (rc < 0) return rc;
  double G[4];
  char e2[256];
  rc = grind_dyn_static_compliance(spec, G, e2, sizeof e2);
  if (rc < 0)
    return grind_fail(err, errsz, rc, "effects.mode: the machine's static compliance: %s", e2);
  const double gzz = G[3], ck = 1.0 / k;
  if (!(ck < gzz))
    return grind_fail(err, errsz, GRIND_EINVAL,
                      "effects.mode.k_N_per_um = %.17g: the extra mode's compliance 1/k = %.6g "
                      "um/N is not below the machine's static Z compliance G_zz = %.6g um/N; "
                      "the machine keeps its static stiffness, so the mode must be stiffer than "
                      "the whole machine: allowed is k_N_per_um > %.6g (1/G_zz)",
                      k * 1e-6, ck * 1e6, gzz * 1e6, 1e-6 / gzz);
  if (spec->nmodes + 1 > room_n)
    return grind_fail(err, errsz, GRIND_ERANGE, "effects.mode: no room for one more mode "
                      "(%d of %d taken)", spec->nmodes, room_n);
  const double factor = (gzz - ck) / gzz, r = sqrt(factor);
  for (int i = 0; i < spec->nmodes; i++) {
    grind_dyn_mode* md = &room[i];
    if (md->kind == GRIND_DYN_MODE_MASS) {
      const double nd = hypot(md->dir[0], md->dir[1]);
      const double ey = md->dir[0] / nd, ez = md->dir[1] / nd;
      const double n2 = ey * ey + factor * ez * ez;      /* |S e|^2 */
      const double n = sqrt(n2);
      md->dir[0] = ey / n;
      md->dir[1] = r * ez / n;
      md->mass_kg /= n2;
    } else {
      md->residue[1] *= r;
      md->residue[2] *= r;
      md->residue[3] *= factor;
    }
  }
  spec->D[1] *= r;
  spec->D[2] *= r;
  spec->D[3] *= factor;
  room[spec->nmodes++] = (grind_dyn_mode){GRIND_DYN_WHEEL, GRIND_DYN_MODE_MASS, p[F], p[ZETA],
                                          k / (w * w), {0.0, 1.0}, {0, 0, 0, 0}};
  return GRIND_OK;
}

const grind_effect_desc grind_effect_desc_mode = {
    .name = "mode",
    .summary = "an extra radial (Z) structural mode in series with the machine, whose other "
               "Z compliance is stiffened to keep its static stiffness (paper §2.5, §4)",
    .order = 50,
    .nparams = 3,
    .params = params,
    .structure = structure,
};
