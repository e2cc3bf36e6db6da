/*
 * runconf.c -- the run configuration file (runconf.h): its lines, its numbers, and the
 * model, programme and structure they describe.
 *
 * The file is written by a program (grindtools/cosim.py) but read by a person when it is
 * wrong, so every refusal names the file:line, the key, the value and what is allowed,
 * as the makers' messages do.  read() and parse() share one parser (take_text): a file
 * and the same bytes in memory give the same lines and the same hash.
 */
#include "grind/runconf.h"

#include <errno.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "internal.h"

/* Large enough for the largest structure the format carries (a dense 4096-state A in
 * hexadecimal floats is about 0.4 GiB); a bigger file is a mistake. */
#define RC_MAX_BYTES ((size_t)1 << 30)

/* FNV-1a, 64 bit, with the published offset basis and prime. */
#define FNV64_OFFSET 14695981039346656037ull
#define FNV64_PRIME 1099511628211ull

static uint64_t fnv1a64(const char* p, size_t n) {
  uint64_t h = FNV64_OFFSET;
  for (size_t i = 0; i < n; i++) h = (h ^ (unsigned char)p[i]) * FNV64_PRIME;
  return h;
}

/* ---- lines -------------------------------------------------------------------------- */

static char* trim(char* s) {
  while (*s == ' ' || *s == '\t') s++;
  char* e = s + strlen(s);
  while (e > s && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r' || e[-1] == '\n')) *--e = 0;
  return s;
}

/* Empties c and names it (the path or parse's name); a name that does not fit is refused
 * rather than cut, so that no message names another file. */
static int start(grind_runconf* c, const char* name, char* err, size_t errsz) {
  memset(c, 0, sizeof *c);
  if ((size_t)snprintf(c->path, sizeof c->path, "%s", name) >= sizeof c->path) {
    c->path[0] = 0;
    return grind_fail(err, errsz, GRIND_EINVAL, "%.200s...: path longer than %zu bytes",
                      name, sizeof c->path - 1);
  }
  return GRIND_OK;
}

/* The 1-based line of byte offset `at` of text. */
static int line_of(const char* text, size_t at) {
  int line = 1;
  for (size_t i = 0; i < at; i++) line += text[i] == '\n';
  return line;
}

static int add_kv(grind_runconf* c, size_t* cap, grind_runconf_kv kv, char* err, size_t errsz) {
  if ((size_t)c->n == *cap) {
    size_t ncap = *cap ? 2 * *cap : 64;
    grind_runconf_kv* p = realloc(c->kv, ncap * sizeof *p);
    if (!p)
      return grind_fail(err, errsz, GRIND_ENOMEM, "%s:%d: out of memory (%zu lines)", c->path,
                        kv.line, ncap);
    c->kv = p;
    *cap = ncap;
  }
  c->kv[c->n++] = kv;
  return GRIND_OK;
}

/* The parser: takes text (len bytes and a NUL after them, malloc'd; c owns it from here,
 * and frees it on error), hashes it and splits it into key = value lines in place. */
static int take_text(grind_runconf* c, char* text, size_t len, char* err, size_t errsz) {
  c->text = text;
  c->hash = fnv1a64(text, len);
  const char* nul = memchr(text, 0, len);
  if (nul) {
    int rc = grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: a NUL byte (byte %zu): allowed: "
                        "text only", c->path, line_of(text, (size_t)(nul - text)),
                        (size_t)(nul - text));
    grind_runconf_free(c);
    return rc;
  }
  size_t cap = 0;
  int line = 0;
  for (char* p = text; p && *p;) {
    char* nl = strchr(p, '\n');
    if (nl) *nl = 0;
    line++;
    char* s = trim(p);
    p = nl ? nl + 1 : NULL;
    if (!*s || *s == '#') continue;
    char* eq = strchr(s, '=');
    int rc = GRIND_OK;
    if (!eq || eq == s) {
      rc = grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: '%.60s': allowed: 'key = value', "
                      "a blank line or a '#' comment", c->path, line, s);
    } else {
      *eq = 0;
      rc = add_kv(c, &cap, (grind_runconf_kv){trim(s), trim(eq + 1), line}, err, errsz);
    }
    if (rc < 0) {
      grind_runconf_free(c);
      return rc;
    }
  }
  return GRIND_OK;
}

int grind_runconf_parse(grind_runconf* c, const char* text, size_t len, const char* name,
                        char* err, size_t errsz) {
  if (!c || (!text && len))
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_parse: NULL argument");
  int rc = start(c, name ? name : "(text)", err, errsz);
  if (rc < 0) return rc;
  if (len > RC_MAX_BYTES)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: %zu bytes: allowed: at most 1 GiB",
                      c->path, len);
  char* copy = malloc(len + 1);
  if (!copy)
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory (%zu bytes)", c->path, len);
  if (len) memcpy(copy, text, len);
  copy[len] = 0;
  return take_text(c, copy, len, err, errsz);
}

/* The whole of an open file into a malloc'd buffer with a NUL after it. */
static int slurp(FILE* f, const char* path, char** out, size_t* outlen, char* err,
                 size_t errsz) {
  long len;
  if (fseek(f, 0, SEEK_END) != 0 || (len = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0)
    return grind_fail(err, errsz, GRIND_EIO, "%s: cannot seek (%s): allowed: a regular file",
                      path, strerror(errno));
  if ((unsigned long)len > RC_MAX_BYTES)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: %ld bytes: allowed: at most 1 GiB", path,
                      len);
  char* text = malloc((size_t)len + 1);
  if (!text)
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory (%ld bytes)", path, len);
  if (fread(text, 1, (size_t)len, f) != (size_t)len) {
    int e = ferror(f) ? errno : 0;
    free(text);
    return grind_fail(err, errsz, GRIND_EIO, "%s: read failed: %s", path,
                      e ? strerror(e) : "shorter than its size (changed while read?)");
  }
  text[len] = 0;
  *out = text;
  *outlen = (size_t)len;
  return GRIND_OK;
}

int grind_runconf_read(grind_runconf* c, const char* path, char* err, size_t errsz) {
  if (!c || !path)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_read: NULL argument");
  int rc = start(c, path, err, errsz);
  if (rc < 0) return rc;
  FILE* f = fopen(path, "rb");
  if (!f) return grind_fail(err, errsz, GRIND_EIO, "%s: cannot open: %s", path, strerror(errno));
  char* text = NULL;
  size_t len = 0;
  rc = slurp(f, path, &text, &len, err, errsz);
  if (fclose(f) != 0 && rc == GRIND_OK)
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: read failed: %s", path, strerror(errno));
  if (rc < 0) {
    free(text);
    return rc;
  }
  return take_text(c, text, len, err, errsz);
}

void grind_runconf_free(grind_runconf* c) {
  if (!c) return;
  free(c->kv);
  free(c->text);
  c->kv = NULL;
  c->text = NULL;
  c->n = 0;
}

grind_runconf* grind_runconf_new(void) { return calloc(1, sizeof(grind_runconf)); }

void grind_runconf_delete(grind_runconf* c) {
  grind_runconf_free(c);
  free(c);
}

size_t grind_sizeof_runconf_kv(void) { return sizeof(grind_runconf_kv); }
size_t grind_sizeof_runconf_source(void) { return sizeof(grind_runconf_source); }

const grind_runconf_kv* grind_runconf_nth(const grind_runconf* c, const char* key, int i) {
  if (!c || !key) return NULL;
  for (int j = 0; j < c->n; j++)
    if (!strcmp(c->kv[j].key, key) && i-- == 0) return &c->kv[j];
  return NULL;
}

const char* grind_runconf_get(const grind_runconf* c, const char* key) {
  const grind_runconf_kv* kv = grind_runconf_nth(c, key, 0);
  return kv ? kv->value : NULL;
}

int grind_runconf_count(const grind_runconf* c, const char* key) {
  int n = 0;
  if (!c || !key) return 0;
  for (int j = 0; j < c->n; j++) n += !strcmp(c->kv[j].key, key);
  return n;
}

uint64_t grind_runconf_hash(const grind_runconf* c) { return c ? c->hash : 0; }

/* ---- numbers ------------------------------------------------------------------------ */

int grind_runconf_double_list(const char* s, double* v, int max) {
  if (!s) return GRIND_EINVAL;
  int n = 0;
  const char* p = s;
  for (;;) {
    while (*p == ' ' || *p == '\t') p++;
    if (!*p) return n;
    char* end;
    double x = strtod(p, &end);   /* C99: hexadecimal floats, inf, nan; overflow gives inf */
    if (end == p || (*end && *end != ' ' && *end != '\t')) return GRIND_EINVAL;
    if (n >= max) return GRIND_EINVAL;
    v[n++] = x;
    p = end;
  }
}

static int all_finite(const double* v, int n) {
  for (int i = 0; i < n; i++)
    if (!isfinite(v[i])) return 0;
  return 1;
}

int grind_runconf_doubles(const char* s, double* v, int n) {
  /* One token more than n makes double_list fail (max reached): exactly n or refused. */
  if (grind_runconf_double_list(s, v, n) != n) return GRIND_EINVAL;
  return all_finite(v, n) ? GRIND_OK : GRIND_EINVAL;
}

/* ---- keys --------------------------------------------------------------------------- */

/* A value for a message: long ones (matrices) shortened. */
#define VAL_FMT "'%.60s%s'"
#define VAL_ARG(s) (s), (strlen(s) > 60 ? "..." : "")

/* The line of a key that names one value: *kv = NULL when absent; refused when repeated
 * (which one would be meant?). */
static int single(const grind_runconf* c, const char* key, const grind_runconf_kv** kv,
                  char* err, size_t errsz) {
  *kv = grind_runconf_nth(c, key, 0);
  const grind_runconf_kv* again = *kv ? grind_runconf_nth(c, key, 1) : NULL;
  if (again)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s given again (first on line %d): "
                      "allowed: once", c->path, again->line, key, (*kv)->line);
  return GRIND_OK;
}

/* One number: 1 when absent (*out keeps its default), 0 when read; finite, or INFINITY
 * too when inf_ok (contact stiffness). */
static int conf_double(const grind_runconf* c, const char* key, double* out, int inf_ok,
                       char* err, size_t errsz) {
  const grind_runconf_kv* kv;
  int rc = single(c, key, &kv, err, errsz);
  if (rc < 0) return rc;
  if (!kv) return 1;
  double v;
  if (grind_runconf_double_list(kv->value, &v, 1) != 1 || isnan(v) ||
      (isinf(v) && (!inf_ok || v < 0)))
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s = " VAL_FMT ": allowed: one finite "
                      "number%s", c->path, kv->line, key, VAL_ARG(kv->value),
                      inf_ok ? " or inf" : "");
  *out = v;
  return 0;
}

/* A whole number in [lo, hi] (the file's numbers are all doubles).  Absent: 1, or refused
 * when required (`why` says who needs it). */
static int conf_whole(const grind_runconf* c, const char* key, double lo, double hi,
                      const char* why, double* out, char* err, size_t errsz) {
  double v = *out;
  int rc = conf_double(c, key, &v, 0, err, errsz);
  if (rc < 0) return rc;
  if (rc == 1) {
    if (!why) return 1;
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: %s missing: %s needs it", c->path, key,
                      why);
  }
  if (!(v >= lo && v <= hi && v == floor(v))) {
    const grind_runconf_kv* kv = grind_runconf_nth(c, key, 0);
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s = " VAL_FMT ": allowed: a whole "
                      "number from %.0f to %.0f", c->path, kv->line, key, VAL_ARG(kv->value),
                      lo, hi);
  }
  *out = v;
  return 0;
}

/* Exactly n finite numbers of a required key into v[n]. */
static int conf_fixed(const grind_runconf* c, const char* key, double* v, int n,
                      const char* why, char* err, size_t errsz) {
  const grind_runconf_kv* kv;
  int rc = single(c, key, &kv, err, errsz);
  if (rc < 0) return rc;
  if (!kv)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: %s missing: %s needs it (%d numbers)",
                      c->path, key, why, n);
  int got = grind_runconf_double_list(kv->value, v, n);
  if (got == n && all_finite(v, n)) return GRIND_OK;
  char given[32];
  const char* what = got == n ? "one is not finite" : "more, or not a number";
  if (got >= 0 && got != n) {
    snprintf(given, sizeof given, "%d given", got);
    what = given;
  }
  return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s = " VAL_FMT ": allowed: %d finite "
                    "numbers (%s)", c->path, kv->line, key, VAL_ARG(kv->value), n, what);
}

/* As conf_fixed, into a malloc'd array (*out; NULL on error). */
static int conf_matrix(const grind_runconf* c, const char* key, int n, const char* why,
                       double** out, char* err, size_t errsz) {
  *out = NULL;
  double* v = malloc((size_t)(n > 0 ? n : 1) * sizeof *v);
  if (!v)
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: %s: out of memory (%d numbers)", c->path,
                      key, n);
  int rc = conf_fixed(c, key, v, n, why, err, errsz);
  if (rc < 0) {
    free(v);
    return rc;
  }
  *out = v;
  return GRIND_OK;
}

/* ---- model -------------------------------------------------------------------------- */

#define CFG_KEY(f, inf_ok) {"cfg." #f, offsetof(grind_config, f), inf_ok}
static const struct cfg_key {
  const char* key;
  size_t offset;
  int inf_ok;
} cfg_keys[] = {
    CFG_KEY(wheel_diameter_m, 0), CFG_KEY(wheel_width_m, 0), CFG_KEY(workpiece_length_m, 0),
    CFG_KEY(workpiece_width_m, 0), CFG_KEY(dx_m, 0), CFG_KEY(dy_m, 0),
    CFG_KEY(max_grid_bytes, 0), CFG_KEY(K_J_per_m3, 0), CFG_KEY(n, 0), CFG_KEY(mu, 0),
    CFG_KEY(chip_thickness_ref_m, 0), CFG_KEY(contact_stiffness_N_per_m, 1),
    CFG_KEY(dt_s, 0), CFG_KEY(filter_tau_s, 0),
};
#define NCFG_KEYS (sizeof cfg_keys / sizeof cfg_keys[0])
/* Every grind_config field has its key (the doubles here, wheel_spin apart, as an int
 * padded to a double's size): a field added to grind.h fails to compile until it is. */
_Static_assert(sizeof(grind_config) == (NCFG_KEYS + 1) * sizeof(double),
               "runconf.c: cfg_keys lacks a grind_config field");

/* A cfg.* key that is no grind_config field is a typo that would silently keep a
 * default: refused, with the fields allowed. */
static int unknown_cfg_key(const grind_runconf* c, char* err, size_t errsz) {
  for (int j = 0; j < c->n; j++) {
    const char* k = c->kv[j].key;
    if (strncmp(k, "cfg.", 4) != 0 || !strcmp(k, "cfg.wheel_spin")) continue;
    size_t i = 0;
    while (i < NCFG_KEYS && strcmp(k, cfg_keys[i].key) != 0) i++;
    if (i < NCFG_KEYS) continue;
    char list[600] = "cfg.wheel_spin";
    for (i = 0; i < NCFG_KEYS; i++) {
      size_t used = strlen(list);
      snprintf(list + used, sizeof list - used, ", %s", cfg_keys[i].key);
    }
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s: not a grind_config field; "
                      "allowed: %s", c->path, c->kv[j].line, k, list);
  }
  return GRIND_OK;
}

/* grind_model_make names the field ("dx_m = -1: must be ..."): said as the file's key,
 * at its line when the file has it. */
static int model_message(const grind_runconf* c, int rc, const char* e2, char* err,
                         size_t errsz) {
  for (size_t i = 0; i < NCFG_KEYS; i++) {
    const char* field = cfg_keys[i].key + 4;
    size_t len = strlen(field);
    if (strncmp(e2, field, len) != 0 || e2[len] != ' ') continue;
    const grind_runconf_kv* kv = grind_runconf_nth(c, cfg_keys[i].key, 0);
    if (kv) return grind_fail(err, errsz, rc, "%s:%d: cfg.%s", c->path, kv->line, e2);
    return grind_fail(err, errsz, rc, "%s: cfg.%s (the default: not in the file)", c->path, e2);
  }
  return grind_fail(err, errsz, rc, "%s: %s", c->path, e2);
}

int grind_runconf_config(const grind_runconf* c, grind_config* cfg, char* err, size_t errsz) {
  if (!c || !cfg)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_config: NULL argument");
  int rc = unknown_cfg_key(c, err, errsz);
  if (rc < 0) return rc;
  grind_config v;   /* *cfg is written only when every key is good */
  grind_config_default(&v);
  for (size_t i = 0; i < NCFG_KEYS; i++) {
    double* p = (double*)((char*)&v + cfg_keys[i].offset);
    if ((rc = conf_double(c, cfg_keys[i].key, p, cfg_keys[i].inf_ok, err, errsz)) < 0) return rc;
  }
  double spin = v.wheel_spin;
  if ((rc = conf_double(c, "cfg.wheel_spin", &spin, 0, err, errsz)) < 0) return rc;
  if (spin != 1 && spin != -1) {
    const grind_runconf_kv* kv = grind_runconf_nth(c, "cfg.wheel_spin", 0);
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: cfg.wheel_spin = '%s': allowed: 1 or "
                      "-1", c->path, kv->line, kv->value);
  }
  v.wheel_spin = (int)spin;
  *cfg = v;
  return GRIND_OK;
}

int grind_runconf_model(const grind_runconf* c, grind_model* m, char* err, size_t errsz) {
  if (!c || !m) return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_model: NULL argument");
  grind_config cfg;
  int rc = grind_runconf_config(c, &cfg, err, errsz);
  if (rc < 0) return rc;
  char e2[400];
  rc = grind_model_make(&cfg, m, e2, sizeof e2);
  return rc < 0 ? model_message(c, rc, e2, err, errsz) : GRIND_OK;
}

/* ---- programme ---------------------------------------------------------------------- */

int grind_runconf_passes(const grind_runconf* c, grind_pass** passes, int* n, char* err,
                         size_t errsz) {
  if (!c || !passes || !n)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_passes: NULL argument");
  *passes = NULL;
  *n = 0;
  int np = grind_runconf_count(c, "pass");
  if (np == 0)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: no 'pass = x_m z_m table_speed_m_per_s "
                      "omega_rad_per_s direction' line: allowed: one or more", c->path);
  grind_pass* p = calloc((size_t)np, sizeof *p);
  if (!p)
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory (%d passes)", c->path, np);
  int i = 0;
  for (int j = 0; j < c->n; j++) {   /* in file order, one scan (nth would rescan) */
    const grind_runconf_kv* kv = &c->kv[j];
    if (strcmp(kv->key, "pass") != 0) continue;
    double v[5];
    if (grind_runconf_doubles(kv->value, v, 5) < 0 || !(v[2] > 0) || !(v[3] > 0) ||
        (v[4] != 1 && v[4] != -1)) {
      free(p);
      return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: pass = " VAL_FMT ": allowed: 5 "
                        "finite numbers x_m z_m table_speed_m_per_s > 0 omega_rad_per_s > 0 "
                        "direction (1 or -1)", c->path, kv->line, VAL_ARG(kv->value));
    }
    p[i++] = (grind_pass){v[0], v[1], v[2], v[3], (int)v[4]};
  }
  *passes = p;
  *n = np;
  return GRIND_OK;
}

/* One number of a return.* key (1 when absent, *out unchanged): finite and above lo (or
 * at least lo when lo_closed), else refused naming the key, the value and `allowed`. */
static int return_number(const grind_runconf* c, const char* key, double lo, int lo_closed,
                         const char* allowed, double* out, char* err, size_t errsz) {
  const grind_runconf_kv* kv;
  int rc = single(c, key, &kv, err, errsz);
  if (rc < 0) return rc;
  if (!kv) return 1;
  double v;
  if (grind_runconf_double_list(kv->value, &v, 1) != 1 || !isfinite(v) ||
      !(lo_closed ? v >= lo : v > lo))
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s = " VAL_FMT ": allowed: %s", c->path,
                      kv->line, key, VAL_ARG(kv->value), allowed);
  *out = v;
  return 0;
}

int grind_runconf_return(const grind_runconf* c, grind_return* r, char* err, size_t errsz) {
  if (!c || !r) return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_return: NULL argument");
  for (int j = 0; j < c->n; j++) {   /* a typo would silently drop the return */
    const char* k = c->kv[j].key;
    if (!strncmp(k, "return.", 7) && strcmp(k, "return.time_s") && strcmp(k, "return.clear_z_m"))
      return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s: not a key of the return between "
                        "strokes; allowed: return.time_s, return.clear_z_m", c->path,
                        c->kv[j].line, k);
  }
  grind_return v = {0, 0};
  int rc = return_number(c, "return.time_s", 0, 1, "one finite number >= 0 (s: the time from "
                         "the end of a stroke to the start of the next; 0: no return)",
                         &v.time_s, err, errsz);
  if (rc < 0) return rc;
  rc = return_number(c, "return.clear_z_m", 0, 0, "one finite number > 0 (m: the Z of the "
                     "wheel's lowest point above the top face while the table returns)",
                     &v.clear_z_m, err, errsz);
  if (rc < 0) return rc;
  if (v.time_s > 0 && rc == 1) {
    const grind_runconf_kv* kv = grind_runconf_nth(c, "return.time_s", 0);
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: return.clear_z_m missing: return.time_s "
                      "= '%s' (line %d) needs it: one finite number > 0 (m)", c->path,
                      kv->value, kv->line);
  }
  *r = v;
  return GRIND_OK;
}

/* ---- structure ---------------------------------------------------------------------- */

/* What a spec points to while it is made; freed together. */
typedef struct parts {
  grind_dyn_mode* modes;
  double *A, *B, *C;
  int *rowptr, *colind;
} parts;

static void parts_free(parts* P) {
  free(P->modes);
  free(P->A);
  free(P->B);
  free(P->C);
  free(P->rowptr);
  free(P->colind);
}

static int spec_modal(const grind_runconf* c, grind_dyn_spec* spec, parts* P, char* err,
                      size_t errsz) {
  int nm = grind_runconf_count(c, "mode");
  P->modes = calloc((size_t)(nm ? nm : 1), sizeof *P->modes);
  if (!P->modes)
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory (%d modes)", c->path, nm);
  int i = 0;
  for (int j = 0; j < c->n; j++) {
    const grind_runconf_kv* kv = &c->kv[j];
    if (strcmp(kv->key, "mode") != 0) continue;
    double v[11];
    if (grind_runconf_doubles(kv->value, v, 11) < 0 || (v[0] != 0 && v[0] != 1) ||
        (v[1] != 0 && v[1] != 1))
      return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: mode = " VAL_FMT ": allowed: 11 "
                        "finite numbers body (0 wheel, 1 workpiece) kind (0 mass, 1 residue) "
                        "f_hz zeta mass_kg dir_y dir_z R_yy R_yz R_zy R_zz", c->path, kv->line,
                        VAL_ARG(kv->value));
    P->modes[i++] = (grind_dyn_mode){(int)v[0], (int)v[1], v[2], v[3], v[4], {v[5], v[6]},
                                     {v[7], v[8], v[9], v[10]}};
  }
  spec->kind = GRIND_DYN_MODAL;
  spec->nmodes = nm;
  spec->modes = P->modes;
  return GRIND_OK;
}

static int spec_dense(const grind_runconf* c, grind_dyn_spec* spec, parts* P, char* err,
                      size_t errsz) {
  const char* why = "machine.kind = dense";
  double nd = 0;
  int rc = conf_whole(c, "dense.n", 1, 4096, why, &nd, err, errsz);
  if (rc < 0) return rc;
  int n = (int)nd;
  if ((rc = conf_matrix(c, "dense.A", n * n, why, &P->A, err, errsz)) < 0 ||
      (rc = conf_matrix(c, "dense.B", 2 * n, why, &P->B, err, errsz)) < 0 ||
      (rc = conf_matrix(c, "dense.C", 2 * n, why, &P->C, err, errsz)) < 0)
    return rc;
  spec->kind = GRIND_DYN_DENSE;
  spec->A = (grind_dyn_matrix){n, n, P->A};
  spec->B = (grind_dyn_matrix){n, 2, P->B};
  spec->C = (grind_dyn_matrix){2, n, P->C};
  return GRIND_OK;
}

/* Indices carried as doubles into ints: whole numbers in [0, hi]. */
static int conf_indices(const grind_runconf* c, const char* key, int count, int hi, int** out,
                        char* err, size_t errsz) {
  double* d;
  int rc = conf_matrix(c, key, count, "machine.kind = sparse", &d, err, errsz);
  if (rc < 0) return rc;
  int* v = malloc((size_t)count * sizeof *v);
  if (!v) {
    free(d);
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: %s: out of memory (%d indices)", c->path,
                      key, count);
  }
  for (int i = 0; i < count; i++) {
    if (!(d[i] >= 0 && d[i] <= hi && d[i] == floor(d[i]))) {
      const grind_runconf_kv* kv = grind_runconf_nth(c, key, 0);
      rc = grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: %s: entry %d = %.17g: allowed: whole "
                      "numbers from 0 to %d", c->path, kv->line, key, i, d[i], hi);
      free(d);
      free(v);
      return rc;
    }
    v[i] = (int)d[i];
  }
  free(d);
  *out = v;
  return GRIND_OK;
}

/* CSR A (sparse.rowptr, sparse.colind as whole numbers, sparse.values), dense B and C. */
static int spec_sparse(const grind_runconf* c, grind_dyn_spec* spec, parts* P, char* err,
                       size_t errsz) {
  const char* why = "machine.kind = sparse";
  double nd = 0, nz = 0;
  int rc = conf_whole(c, "sparse.n", 1, 1e6, why, &nd, err, errsz);
  if (rc < 0) return rc;
  /* nnz <= n^2, and an int (the CSR's type) */
  double nzmax = nd * nd < 2147483647.0 ? nd * nd : 2147483647.0;
  if ((rc = conf_whole(c, "sparse.nnz", 1, nzmax, why, &nz, err, errsz)) < 0) return rc;
  int n = (int)nd, nnz = (int)nz;
  if ((rc = conf_indices(c, "sparse.rowptr", n + 1, nnz, &P->rowptr, err, errsz)) < 0 ||
      (rc = conf_indices(c, "sparse.colind", nnz, n - 1, &P->colind, err, errsz)) < 0 ||
      (rc = conf_matrix(c, "sparse.values", nnz, why, &P->A, err, errsz)) < 0 ||
      (rc = conf_matrix(c, "sparse.B", 2 * n, why, &P->B, err, errsz)) < 0 ||
      (rc = conf_matrix(c, "sparse.C", 2 * n, why, &P->C, err, errsz)) < 0)
    return rc;
  spec->kind = GRIND_DYN_SPARSE;
  spec->A_csr = (grind_dyn_csr){n, nnz, P->rowptr, P->colind, P->A};
  spec->B = (grind_dyn_matrix){n, 2, P->B};
  spec->C = (grind_dyn_matrix){2, n, P->C};
  return GRIND_OK;
}

/* grind_dyn_make's message, at the mode's line when it names one ("mode 2 (wheel): ...").
 * Some of its out-of-memory messages only say which computation failed: said. */
static int dyn_message(const grind_runconf* c, const char* kind, int rc, const char* e2,
                       char* err, size_t errsz) {
  int i;
  const grind_runconf_kv* kv = NULL;
  const char* oom = rc == GRIND_ENOMEM && !strstr(e2, "out of memory") ? " (out of memory)" : "";
  if (!strcmp(kind, "modal") && sscanf(e2, "mode %d", &i) == 1 && i >= 0)
    kv = grind_runconf_nth(c, "mode", i);
  if (kv) return grind_fail(err, errsz, rc, "%s:%d: %s%s", c->path, kv->line, e2, oom);
  return grind_fail(err, errsz, rc, "%s: machine.kind = %s: %s%s", c->path, kind, e2, oom);
}

/* The machine's spec as the file describes it, not yet made: *rigid when machine.kind is
 * none or absent (then nothing else is read), else spec (pointing into *P: parts_free it,
 * on error too), its method, its divergence limit and kind (the file's word). */
static int structure_spec(const grind_runconf* c, grind_dyn_spec* spec, parts* P, int* rigid,
                          int* method, double* limit, const char** kind, char* err,
                          size_t errsz) {
  *rigid = 1;
  const grind_runconf_kv* kk;
  int rc = single(c, "machine.kind", &kk, err, errsz);
  if (rc < 0 || !kk || !strcmp(kk->value, "none")) return rc;   /* rigid */
  *kind = kk->value;
  int (*spec_of)(const grind_runconf*, grind_dyn_spec*, parts*, char*, size_t) =
      !strcmp(*kind, "modal") ? spec_modal : !strcmp(*kind, "dense") ? spec_dense
      : !strcmp(*kind, "sparse") ? spec_sparse : NULL;
  if (!spec_of)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: machine.kind = '%.60s': allowed: none, "
                      "modal, dense, sparse", c->path, kk->line, *kind);
  double m = GRIND_DYN_AUTO;
  if ((rc = conf_whole(c, "machine.method", GRIND_DYN_AUTO, GRIND_DYN_SUNDIALS_FIXED, NULL,
                       &m, err, errsz)) < 0)
    return rc;
  if ((rc = conf_double(c, "machine.diverge_limit_m", limit, 0, err, errsz)) < 0) return rc;
  if (!(*limit > 0)) {
    const grind_runconf_kv* kv = grind_runconf_nth(c, "machine.diverge_limit_m", 0);
    return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: machine.diverge_limit_m = '%s': "
                      "allowed: a positive number (m)", c->path, kv->line, kv->value);
  }
  *method = (int)m;
  grind_dyn_spec_init(spec);
  char why[96];
  snprintf(why, sizeof why, "machine.kind = %s", *kind);
  if ((rc = conf_fixed(c, "machine.D", spec->D, 4, why, err, errsz)) < 0) return rc;
  if ((rc = spec_of(c, spec, P, err, errsz)) < 0) return rc;
  *rigid = 0;
  return GRIND_OK;
}

int grind_runconf_structure(const grind_runconf* c, const grind_model* m, grind_dyn** dyn,
                            double* diverge_limit_m, char* err, size_t errsz) {
  if (!c || !m || !dyn || !diverge_limit_m)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_structure: NULL argument");
  *dyn = NULL;
  *diverge_limit_m = 1e-3;
  grind_dyn_spec spec;
  parts P = {NULL, NULL, NULL, NULL, NULL, NULL};
  int rigid, method;
  double limit = *diverge_limit_m;
  const char* kind = "";
  int rc = structure_spec(c, &spec, &P, &rigid, &method, &limit, &kind, err, errsz);
  if (rc == GRIND_OK && !rigid) {
    char e2[512];
    rc = grind_dyn_make(&spec, m->cfg.dt_s, method, dyn, e2, sizeof e2);
    if (rc < 0) {
      *dyn = NULL;
      rc = dyn_message(c, kind, rc, e2, err, errsz);
    }
  }
  parts_free(&P);
  if (rc == GRIND_OK && !rigid) *diverge_limit_m = limit;
  return rc;
}

/* ---- the loop and the setpoint source ------------------------------------------------ */

/* The "effect" line of the effect a message names ("effects.NAME..." or "effect NAME:"),
 * NULL when it names none. */
static const grind_runconf_kv* effect_line_of(const grind_runconf* c, const char* msg) {
  const char* p = !strncmp(msg, "effects.", 8) ? msg + 8 : !strncmp(msg, "effect ", 7) ? msg + 7
                                                                                      : NULL;
  if (!p) return NULL;
  size_t n = strcspn(p, ".: =");
  for (int j = 0; n && j < c->n; j++) {
    const grind_runconf_kv* kv = &c->kv[j];
    const char* v = kv->value;
    while (*v == ' ' || *v == '\t') v++;
    if (!strcmp(kv->key, "effect") && !strncmp(v, p, n) &&
        (v[n] == 0 || v[n] == ' ' || v[n] == '\t'))
      return kv;
  }
  return NULL;
}

int grind_runconf_loop(const grind_runconf* c, const grind_model* m, grind_loop_model* lm,
                       grind_dyn** dyn, char* err, size_t errsz) {
  if (!c || !m || !lm || !dyn)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_runconf_loop: NULL argument");
  *dyn = NULL;
  grind_dyn_spec spec;
  parts P = {NULL, NULL, NULL, NULL, NULL, NULL};
  int rigid, method;
  double limit = 1e-3;
  const char* kind = "";
  char e2[512];
  int rc = structure_spec(c, &spec, &P, &rigid, &method, &limit, &kind, err, errsz);
  if (rc < 0) goto done;
  if ((rc = grind_loop_model_init(lm, m, NULL, e2, sizeof e2)) < 0) {
    grind_fail(err, errsz, rc, "%s: %s", c->path, e2);
    goto done;
  }
  if (!rigid) lm->diverge_limit_m = limit;
  for (int j = 0; j < c->n; j++) {   /* in file order: the order the effects act in */
    const grind_runconf_kv* kv = &c->kv[j];
    if (strcmp(kv->key, "effect") != 0) continue;
    const grind_effect_desc* d = NULL;
    double si[GRIND_EFFECT_MAX_PARAMS];
    if ((rc = grind_effect_parse(kv->value, &d, si, e2, sizeof e2)) < 0 ||
        (rc = grind_loop_add_effect(lm, d, si, e2, sizeof e2)) < 0) {
      grind_fail(err, errsz, rc, "%s:%d: effect = " VAL_FMT ": %s", c->path, kv->line,
                 VAL_ARG(kv->value), e2);
      goto done;
    }
  }
  /* The structure, as the effects make it (an extra mode): once, after they are in. */
  if ((rc = grind_loop_make_structure(lm, rigid ? NULL : &spec, method, dyn, e2,
                                      sizeof e2)) < 0) {
    const grind_runconf_kv* kv = effect_line_of(c, e2);
    if (kv)
      grind_fail(err, errsz, rc, "%s:%d: effect = " VAL_FMT ": %s", c->path, kv->line,
                 VAL_ARG(kv->value), e2);
    else
      dyn_message(c, kind, rc, e2, err, errsz);
  }
done:
  parts_free(&P);
  if (rc < 0) {
    grind_dyn_free(*dyn);
    *dyn = NULL;
  }
  return rc;
}

static int table_poses(const grind_runconf* c, grind_runconf_source* out, int np, char* err,
                       size_t errsz) {
  out->poses = malloc((size_t)np * sizeof *out->poses);
  if (!out->poses)
    return grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory (%d poses)", c->path, np);
  int i = 0;
  for (int j = 0; j < c->n; j++) {
    const grind_runconf_kv* kv = &c->kv[j];
    if (strcmp(kv->key, "pose") != 0) continue;
    double v[4];
    if (grind_runconf_doubles(kv->value, v, 4) < 0 || !(v[3] > 0))
      return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: pose = " VAL_FMT ": allowed: 4 "
                        "finite numbers x_m y_m z_m omega_rad_per_s > 0", c->path, kv->line,
                        VAL_ARG(kv->value));
    out->poses[i++] = (grind_pose){v[0], v[1], v[2], v[3]};
  }
  return GRIND_OK;
}

int grind_runconf_source_make(const grind_runconf* c, const grind_model* m,
                         grind_runconf_source* out, char* err, size_t errsz) {
  memset(out, 0, sizeof *out);
  int np = grind_runconf_count(c, "pose"), rc;
  if (np > 0) {
    if (grind_runconf_count(c, "pass") > 0)
      return grind_fail(err, errsz, GRIND_EINVAL, "%s: both 'pass' and 'pose' lines: allowed: "
                        "a programme of passes or a table of poses", c->path);
    grind_return ret;
    if ((rc = grind_runconf_return(c, &ret, err, errsz)) < 0) return rc;
    if (ret.time_s > 0) {
      const grind_runconf_kv* kv = grind_runconf_nth(c, "return.time_s", 0);
      return grind_fail(err, errsz, GRIND_EINVAL, "%s:%d: return.time_s = '%s' with 'pose' "
                        "lines: allowed: a return between strokes only with a programme of "
                        "passes (a table's poses are all given)", c->path, kv->line, kv->value);
    }
    double datum = 0;
    if ((rc = conf_double(c, "source.datum_z_m", &datum, 0, err, errsz)) < 0) return rc;
    if ((rc = table_poses(c, out, np, err, errsz)) < 0) {
      grind_runconf_source_free(out);
      return rc;
    }
    out->table = (grind_table_source){m, out->poses, np, datum};
    out->src = grind_table_source_as_source(&out->table);
    return GRIND_OK;
  }
  grind_return ret;
  if ((rc = grind_runconf_return(c, &ret, err, errsz)) < 0) return rc;
  grind_pass* passes = NULL;
  int n = 0;
  if ((rc = grind_runconf_passes(c, &passes, &n, err, errsz)) < 0) return rc;
  char e2[512];
  rc = grind_programme_source_make_returns(&out->programme, m, passes, n, &ret, e2, sizeof e2);
  free(passes);
  if (rc < 0) {   /* said at the line of the key it names (return.time_s or .clear_z_m) */
    const char* key = !strncmp(e2, "return.clear_z_m", 16) ? "return.clear_z_m"
                      : !strncmp(e2, "return.time_s", 13) ? "return.time_s" : NULL;
    const grind_runconf_kv* kv = key ? grind_runconf_nth(c, key, 0) : NULL;
    if (kv) return grind_fail(err, errsz, rc, "%s:%d: %s", c->path, kv->line, e2);
    return grind_fail(err, errsz, rc, "%s: %s", c->path, e2);
  }
  out->src = grind_programme_source_as_source(&out->programme);
  return GRIND_OK;
}

void grind_runconf_source_free(grind_runconf_source* s) {
  grind_programme_source_free(&s->programme);
  free(s->poses);
  s->poses = NULL;
}

int grind_runconf_checkpoint_every(const grind_runconf* c, int64_t* every, char* err,
                                   size_t errsz) {
  double v = 0;
  int rc = conf_whole(c, "checkpoint.every_steps", 0, 1e15, NULL, &v, err, errsz);
  if (rc < 0) return rc;
  *every = (int64_t)v;
  return GRIND_OK;
}
