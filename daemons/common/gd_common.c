/*
 * gd_common.c -- the daemons' shared plumbing (see gd_common.h).
 */
#define _POSIX_C_SOURCE 200809L
#include "gd_common.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#ifdef GD_HAVE_SYSTEMD
#include <systemd/sd-daemon.h>
#endif

#include "grindmsg_daemon_status_t.h"

#ifdef SCHED_RESET_ON_FORK
#define GD_SCHED_RESET_ON_FORK SCHED_RESET_ON_FORK
#else
#define GD_SCHED_RESET_ON_FORK 0x40000000 /* Linux's value (sched.h hides it without _GNU_SOURCE) */
#endif

static void errf(char* err, size_t errsz, const char* fmt, ...) {
  if (!err || !errsz) return;
  va_list ap;
  va_start(ap, fmt);
  vsnprintf(err, errsz, fmt, ap);
  va_end(ap);
}

/* ---- configuration ---------------------------------------------------------------- */

static char* trim(char* s) {
  while (*s == ' ' || *s == '\t') s++;
  char* e = s + strlen(s);
  while (e > s && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r' || e[-1] == '\n')) *--e = 0;
  return s;
}

int gd_conf_read(gd_conf* c, const char* path, char* err, size_t errsz) {
  memset(c, 0, sizeof *c);
  snprintf(c->path, sizeof c->path, "%s", path);
  FILE* f = fopen(path, "rb");
  if (!f) {
    errf(err, errsz, "%s: cannot open: %s", path, strerror(errno));
    return -1;
  }
  fseek(f, 0, SEEK_END);
  long len = ftell(f);
  fseek(f, 0, SEEK_SET);
  if (len < 0 || len > (1L << 30)) {
    fclose(f);
    errf(err, errsz, "%s: unreadable or larger than 1 GiB", path);
    return -1;
  }
  c->text = malloc((size_t)len + 1);
  if (!c->text || fread(c->text, 1, (size_t)len, f) != (size_t)len) {
    fclose(f);
    free(c->text);
    c->text = NULL;
    errf(err, errsz, "%s: read failed", path);
    return -1;
  }
  fclose(f);
  c->text[len] = 0;
  uint64_t h = 1469598103934665603ull;
  for (long i = 0; i < len; i++) h = (h ^ (unsigned char)c->text[i]) * 1099511628211ull;
  c->hash = h;
  int cap = 0, line = 0;
  for (char* p = c->text; p && *p;) {
    char* nl = strchr(p, '\n');
    if (nl) *nl = 0;
    line++;
    char* s = trim(p);
    p = nl ? nl + 1 : NULL;
    if (!*s || *s == '#') continue;
    char* eq = strchr(s, '=');
    if (!eq) {
      errf(err, errsz, "%s:%d: expected key = value, got '%.60s'", path, line, s);
      gd_conf_free(c);
      return -1;
    }
    *eq = 0;
    if (c->n == cap) {
      cap = cap ? 2 * cap : 64;
      gd_kv* kv = realloc(c->kv, (size_t)cap * sizeof *kv);
      if (!kv) {
        errf(err, errsz, "%s: out of memory", path);
        gd_conf_free(c);
        return -1;
      }
      c->kv = kv;
    }
    c->kv[c->n++] = (gd_kv){trim(s), trim(eq + 1), line};
  }
  return 0;
}

void gd_conf_free(gd_conf* c) {
  free(c->kv);
  free(c->text);
  c->kv = NULL;
  c->text = NULL;
  c->n = 0;
}

const gd_kv* gd_conf_nth(const gd_conf* c, const char* key, int i) {
  for (int j = 0; j < c->n; j++)
    if (!strcmp(c->kv[j].key, key) && i-- == 0) return &c->kv[j];
  return NULL;
}

const char* gd_conf_get(const gd_conf* c, const char* key) {
  const gd_kv* kv = gd_conf_nth(c, key, 0);
  return kv ? kv->value : NULL;
}

int gd_conf_count(const gd_conf* c, const char* key) {
  int n = 0;
  for (int j = 0; j < c->n; j++) n += !strcmp(c->kv[j].key, key);
  return n;
}

int gd_parse_double_list(const char* s, double* v, int max) {
  int n = 0;
  const char* p = s;
  for (;;) {
    while (*p == ' ' || *p == '\t') p++;
    if (!*p) return n;
    char* end;
    errno = 0;
    double x = strtod(p, &end);
    if (end == p || (*end && *end != ' ' && *end != '\t')) return -1;
    if (n >= max) return -1;
    v[n++] = x;
    p = end;
  }
}

int gd_parse_doubles(const char* s, double* v, int n) {
  if (!s) return -1;
  int got = gd_parse_double_list(s, v, n);
  if (got != n) return -1;
  /* One more token would have made gd_parse_double_list fail (max reached). */
  return gd_all_finite(v, n) ? 0 : -1;
}

int gd_all_finite(const double* v, int n) {
  for (int i = 0; i < n; i++)
    if (!isfinite(v[i])) return 0;
  return 1;
}

/* One double key, or INFINITY allowed when inf_ok (contact stiffness). */
static int conf_double(const gd_conf* c, const char* key, double* out, int inf_ok, char* err,
                       size_t errsz) {
  const gd_kv* kv = gd_conf_nth(c, key, 0);
  if (!kv) return 1; /* absent: keep the default */
  double v;
  if (gd_parse_double_list(kv->value, &v, 1) != 1 || isnan(v) || (isinf(v) && !inf_ok)) {
    errf(err, errsz, "%s:%d: %s = '%s': expected one finite number", c->path, kv->line, key,
         kv->value);
    return -1;
  }
  *out = v;
  return 0;
}

int gd_conf_model(const gd_conf* c, grind_model* m, char* err, size_t errsz) {
  grind_config cfg;
  grind_config_default(&cfg);
  struct { const char* key; double* p; int inf_ok; } keys[] = {
      {"cfg.wheel_diameter_m", &cfg.wheel_diameter_m, 0},
      {"cfg.wheel_width_m", &cfg.wheel_width_m, 0},
      {"cfg.workpiece_length_m", &cfg.workpiece_length_m, 0},
      {"cfg.workpiece_width_m", &cfg.workpiece_width_m, 0},
      {"cfg.dx_m", &cfg.dx_m, 0},
      {"cfg.dy_m", &cfg.dy_m, 0},
      {"cfg.max_grid_bytes", &cfg.max_grid_bytes, 0},
      {"cfg.K_J_per_m3", &cfg.K_J_per_m3, 0},
      {"cfg.n", &cfg.n, 0},
      {"cfg.mu", &cfg.mu, 0},
      {"cfg.chip_thickness_ref_m", &cfg.chip_thickness_ref_m, 0},
      {"cfg.contact_stiffness_N_per_m", &cfg.contact_stiffness_N_per_m, 1},
      {"cfg.dt_s", &cfg.dt_s, 0},
      {"cfg.filter_tau_s", &cfg.filter_tau_s, 0},
  };
  for (size_t i = 0; i < sizeof keys / sizeof keys[0]; i++)
    if (conf_double(c, keys[i].key, keys[i].p, keys[i].inf_ok, err, errsz) < 0) return -1;
  double spin = cfg.wheel_spin;
  if (conf_double(c, "cfg.wheel_spin", &spin, 0, err, errsz) < 0) return -1;
  if (spin != 1 && spin != -1) {
    errf(err, errsz, "%s: cfg.wheel_spin = %g: must be 1 or -1", c->path, spin);
    return -1;
  }
  cfg.wheel_spin = (int)spin;
  char e2[400];
  int rc = grind_model_make(&cfg, m, e2, sizeof e2);
  if (rc < 0) {
    errf(err, errsz, "%s: %s", c->path, e2);
    return -1;
  }
  return 0;
}

int gd_conf_passes(const gd_conf* c, grind_pass** passes, int* npasses, char* err,
                   size_t errsz) {
  int n = gd_conf_count(c, "pass");
  *passes = NULL;
  *npasses = 0;
  if (n == 0) {
    errf(err, errsz, "%s: no 'pass = x_m z_m speed omega direction' line", c->path);
    return -1;
  }
  grind_pass* p = calloc((size_t)n, sizeof *p);
  if (!p) return -1;
  for (int i = 0; i < n; i++) {
    const gd_kv* kv = gd_conf_nth(c, "pass", i);
    double v[5];
    if (gd_parse_doubles(kv->value, v, 5) < 0 || !(v[2] > 0) || !(v[3] > 0) ||
        (v[4] != 1 && v[4] != -1)) {
      errf(err, errsz, "%s:%d: pass = '%.80s': expected x_m z_m speed>0 omega>0 direction(+-1)",
           c->path, kv->line, kv->value);
      free(p);
      return -1;
    }
    p[i] = (grind_pass){v[0], v[1], v[2], v[3], (int)v[4]};
  }
  *passes = p;
  *npasses = n;
  return 0;
}

static int conf_matrix(const gd_conf* c, const char* key, int n, double** out, char* err,
                       size_t errsz) {
  const gd_kv* kv = gd_conf_nth(c, key, 0);
  if (!kv) {
    errf(err, errsz, "%s: %s missing", c->path, key);
    return -1;
  }
  double* v = malloc((size_t)(n > 0 ? n : 1) * sizeof *v);
  if (!v || gd_parse_doubles(kv->value, v, n) < 0) {
    errf(err, errsz, "%s:%d: %s: expected %d finite numbers", c->path, kv->line, key, n);
    free(v);
    return -1;
  }
  *out = v;
  return 0;
}

int gd_conf_machine(const gd_conf* c, const grind_model* m, gd_machine* mach,
                    grind_loop_model* lm, char* err, size_t errsz) {
  memset(mach, 0, sizeof *mach);
  mach->diverge_limit_m = 1e-3;
  const char* kind = gd_conf_get(c, "machine.kind");
  char e2[512];
  int rc = 0;
  if (kind && strcmp(kind, "none") != 0) {
    grind_dyn_spec spec;
    grind_dyn_spec_init(&spec);
    double method = 0;
    if (conf_double(c, "machine.method", &method, 0, err, errsz) < 0) return -1;
    if (conf_double(c, "machine.diverge_limit_m", &mach->diverge_limit_m, 0, err, errsz) < 0)
      return -1;
    if (gd_parse_doubles(gd_conf_get(c, "machine.D"), spec.D, 4) < 0) {
      errf(err, errsz, "%s: machine.D: expected 4 finite numbers", c->path);
      return -1;
    }
    grind_dyn_mode* modes = NULL;
    double *A = NULL, *B = NULL, *C = NULL;
    if (!strcmp(kind, "modal")) {
      int nm = gd_conf_count(c, "mode");
      modes = calloc((size_t)(nm ? nm : 1), sizeof *modes);
      if (!modes) return -1;
      for (int i = 0; i < nm; i++) {
        const gd_kv* kv = gd_conf_nth(c, "mode", i);
        double v[11];
        if (gd_parse_doubles(kv->value, v, 11) < 0) {
          errf(err, errsz, "%s:%d: mode: expected 11 numbers (body kind f zeta mass d0 d1 "
               "r0 r1 r2 r3)", c->path, kv->line);
          free(modes);
          return -1;
        }
        modes[i] = (grind_dyn_mode){(int)v[0], (int)v[1], v[2], v[3], v[4], {v[5], v[6]},
                                    {v[7], v[8], v[9], v[10]}};
      }
      spec.kind = GRIND_DYN_MODAL;
      spec.nmodes = nm;
      spec.modes = modes;
    } else if (!strcmp(kind, "dense")) {
      double nd = 0;
      if (conf_double(c, "dense.n", &nd, 0, err, errsz) != 0 || !(nd >= 1 && nd <= 4096)) {
        errf(err, errsz, "%s: dense.n: expected 1..4096 states", c->path);
        return -1;
      }
      int n = (int)nd;
      if (conf_matrix(c, "dense.A", n * n, &A, err, errsz) < 0 ||
          conf_matrix(c, "dense.B", 2 * n, &B, err, errsz) < 0 ||
          conf_matrix(c, "dense.C", 2 * n, &C, err, errsz) < 0) {
        free(A);
        free(B);
        return -1;
      }
      spec.kind = GRIND_DYN_DENSE;
      spec.A = (grind_dyn_matrix){n, n, A};
      spec.B = (grind_dyn_matrix){n, 2, B};
      spec.C = (grind_dyn_matrix){2, n, C};
    } else if (!strcmp(kind, "sparse")) {
      /* CSR A (sparse.rowptr, sparse.colind as integers, sparse.values), dense B and C */
      double nd = 0, nz = 0;
      if (conf_double(c, "sparse.n", &nd, 0, err, errsz) != 0 || !(nd >= 1 && nd <= 1e6) ||
          nd != floor(nd) || conf_double(c, "sparse.nnz", &nz, 0, err, errsz) != 0 ||
          !(nz >= 1 && nz <= nd * nd) || nz != floor(nz)) {
        errf(err, errsz, "%s: sparse.n, sparse.nnz: expected 1 <= n <= 1e6 states and "
             "1 <= nnz <= n^2 entries, whole numbers", c->path);
        return -1;
      }
      int n = (int)nd, nnz = (int)nz;
      double *rp = NULL, *ci = NULL;
      if (conf_matrix(c, "sparse.rowptr", n + 1, &rp, err, errsz) < 0 ||
          conf_matrix(c, "sparse.colind", nnz, &ci, err, errsz) < 0 ||
          conf_matrix(c, "sparse.values", nnz, &A, err, errsz) < 0 ||
          conf_matrix(c, "sparse.B", 2 * n, &B, err, errsz) < 0 ||
          conf_matrix(c, "sparse.C", 2 * n, &C, err, errsz) < 0) {
        free(rp), free(ci), free(A), free(B);
        return -1;
      }
      int* irp = malloc((size_t)(n + 1) * sizeof *irp);
      int* ici = malloc((size_t)nnz * sizeof *ici);
      int bad = !irp || !ici;
      for (int i = 0; !bad && i <= n; i++) {
        bad = rp[i] != floor(rp[i]) || rp[i] < 0 || rp[i] > nnz;
        irp[i] = (int)rp[i];
      }
      for (int i = 0; !bad && i < nnz; i++) {
        bad = ci[i] != floor(ci[i]) || ci[i] < 0 || ci[i] >= n;
        ici[i] = (int)ci[i];
      }
      free(rp);
      free(ci);
      if (bad) {
        errf(err, errsz, "%s: sparse.rowptr / sparse.colind: expected whole numbers in 0..nnz "
             "and 0..n-1", c->path);
        free(irp), free(ici), free(A), free(B), free(C);
        return -1;
      }
      spec.kind = GRIND_DYN_SPARSE;
      spec.A_csr = (grind_dyn_csr){n, nnz, irp, ici, A};
      spec.B = (grind_dyn_matrix){n, 2, B};
      spec.C = (grind_dyn_matrix){2, n, C};
      rc = grind_dyn_make(&spec, m->cfg.dt_s, (int)method, &mach->dyn, e2, sizeof e2);
      free(irp);
      free(ici);
      goto made;
    } else {
      errf(err, errsz, "%s: machine.kind = '%s': allowed: none, modal, dense, sparse", c->path,
           kind);
      return -1;
    }
    rc = grind_dyn_make(&spec, m->cfg.dt_s, (int)method, &mach->dyn, e2, sizeof e2);
  made:
    free(modes);
    free(A);
    free(B);
    free(C);
    if (rc < 0) {
      errf(err, errsz, "%s: machine: %s", c->path, e2);
      return -1;
    }
  }
  if (grind_loop_model_init(lm, m, mach->dyn, e2, sizeof e2) < 0) {
    errf(err, errsz, "%s: %s", c->path, e2);
    return -1;
  }
  lm->diverge_limit_m = mach->diverge_limit_m;
  int ne = gd_conf_count(c, "effect");
  for (int i = 0; i < ne; i++) {
    const gd_kv* kv = gd_conf_nth(c, "effect", i);
    const grind_effect_desc* d;
    double si[GRIND_EFFECT_MAX_PARAMS];
    if (grind_effect_parse(kv->value, &d, si, e2, sizeof e2) < 0 ||
        grind_loop_add_effect(lm, d, si, e2, sizeof e2) < 0) {
      errf(err, errsz, "%s:%d: %s", c->path, kv->line, e2);
      return -1;
    }
  }
  return 0;
}

/* ---- signals ----------------------------------------------------------------------- */

static int sig_pipe[2] = {-1, -1};

static void on_signal(int sig) {
  int saved = errno;
  unsigned char b = (unsigned char)sig;
  if (write(sig_pipe[1], &b, 1) < 0) { /* pipe full: a signal is pending anyway */ }
  errno = saved;
}

int gd_signals_install(void) {
  if (pipe(sig_pipe) < 0) return -1;
  for (int i = 0; i < 2; i++) {
    fcntl(sig_pipe[i], F_SETFL, fcntl(sig_pipe[i], F_GETFL) | O_NONBLOCK);
    fcntl(sig_pipe[i], F_SETFD, FD_CLOEXEC);
  }
  struct sigaction sa;
  memset(&sa, 0, sizeof sa);
  sa.sa_handler = on_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, NULL);
  sigaction(SIGTERM, &sa, NULL);
  signal(SIGPIPE, SIG_IGN);
  return sig_pipe[0];
}

int gd_signal_pending(int fd) {
  unsigned char b[16];
  int got = 0;
  while (read(fd, b, sizeof b) > 0) got = 1;
  return got;
}

int64_t gd_utime(void) {
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  return (int64_t)ts.tv_sec * 1000000 + ts.tv_nsec / 1000;
}

double gd_mono_s(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

void gd_notify(const char* state) {
#ifdef GD_HAVE_SYSTEMD
  if (getenv("NOTIFY_SOCKET")) sd_notify(0, state);
#else
  (void)state;
#endif
}

double gd_watchdog_s(void) {
#ifdef GD_HAVE_SYSTEMD
  uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0) return 1e-6 * (double)usec;
#endif
  return 0;
}

void gd_watchdog_tick(void) {
  static double interval = -1, next = 0;
  if (interval < 0) interval = 0.5 * gd_watchdog_s();
  if (interval <= 0) return;
  double now = gd_mono_s();
  if (now < next) return;
  gd_notify("WATCHDOG=1");
  next = now + interval;
}

/* ---- status ------------------------------------------------------------------------ */

void gd_publish_status(lcm_t* lcm, const char* name, int state, int64_t step,
                       const gd_counters* k, const char* message) {
  grindmsg_daemon_status_t st;
  memset(&st, 0, sizeof st);
  st.utime = gd_utime();
  st.step = step;
  strncpy((char*)st.name, name, sizeof st.name - 1);
  st.pid = (int32_t)getpid();
  st.state = state;
  st.rx_ok = k->rx_ok;
  st.rx_bad_decode = k->rx_bad_decode;
  st.rx_bad_value = k->rx_bad_value;
  st.rx_bad_step = k->rx_bad_step;
  st.rx_duplicate = k->rx_duplicate;
  st.tx_retransmit = k->tx_retransmit;
  st.deadline_misses = k->deadline_misses;
  st.late = k->late;
  st.lost = k->lost;
  st.process_warnings = k->process_warnings;
  strncpy((char*)st.message, message ? message : "", sizeof st.message - 1);
  grindmsg_daemon_status_t_publish(lcm, GD_CH_STATUS, &st);
}

static void json_string(FILE* f, const char* s) {
  fputc('"', f);
  for (; s && *s; s++) {
    unsigned char ch = (unsigned char)*s;
    if (ch == '"' || ch == '\\') fprintf(f, "\\%c", ch);
    else if (ch < 0x20) fprintf(f, "\\u%04x", ch);
    else fputc(ch, f);
  }
  fputc('"', f);
}

static const char* state_name(int state) {
  static const char* names[] = {"starting", "ready", "running", "done", "safe_stop", "error"};
  return state >= 0 && state <= 5 ? names[state] : "unknown";
}

int gd_write_status_json(const char* path, const char* name, int state, int64_t step,
                         const gd_counters* k, const char* message, const char* extra) {
  char tmp[600];
  snprintf(tmp, sizeof tmp, "%s.tmp", path);
  FILE* f = fopen(tmp, "w");
  if (!f) return -1;
  fprintf(f, "{\n  \"name\": ");
  json_string(f, name);
  fprintf(f, ",\n  \"pid\": %d,\n  \"state\": \"%s\",\n  \"step\": %lld,\n", (int)getpid(),
          state_name(state), (long long)step);
  fprintf(f, "  \"rx_ok\": %lld,\n  \"rx_bad_decode\": %lld,\n  \"rx_bad_value\": %lld,\n"
             "  \"rx_bad_step\": %lld,\n  \"rx_duplicate\": %lld,\n  \"tx_retransmit\": %lld,\n"
             "  \"deadline_misses\": %lld,\n  \"late\": %lld,\n  \"lost\": %lld,\n"
             "  \"process_warnings\": %lld,\n  \"message\": ",
          (long long)k->rx_ok, (long long)k->rx_bad_decode, (long long)k->rx_bad_value,
          (long long)k->rx_bad_step, (long long)k->rx_duplicate, (long long)k->tx_retransmit,
          (long long)k->deadline_misses, (long long)k->late, (long long)k->lost,
          (long long)k->process_warnings);
  json_string(f, message);
  fprintf(f, "%s%s\n}\n", extra && *extra ? ",\n" : "", extra ? extra : "");
  int bad = ferror(f);
  if (fclose(f) != 0 || bad) return -1;
  return rename(tmp, path);
}

/* ---- soft real-time mode ----------------------------------------------------------- */

#include <sched.h>
#include <sys/mman.h>

int gd_rt_setup(const char* name, int prio) {
  int got = 0;
  if (mlockall(MCL_CURRENT | MCL_FUTURE) == 0) got |= 1;
  else fprintf(stderr, "%s: warning: mlockall not permitted (%s): memory not locked\n", name,
               strerror(errno));
  struct sched_param sp;
  memset(&sp, 0, sizeof sp);
  sp.sched_priority = prio;
  /* SCHED_RESET_ON_FORK: a child (grind-processd's checkpoint writer) runs SCHED_OTHER and
   * cannot starve the loop that forked it. */
  if (sched_setscheduler(0, SCHED_FIFO | GD_SCHED_RESET_ON_FORK, &sp) == 0) got |= 2;
  else fprintf(stderr, "%s: warning: SCHED_FIFO not permitted (%s): running SCHED_OTHER\n",
               name, strerror(errno));
  return got;
}

int64_t gd_mono_ns(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

int gd_rt_init(gd_rt* r, int64_t period_ns, int64_t cap) {
  memset(r, 0, sizeof *r);
  r->period_ns = period_ns;
  r->cap = cap > 0 ? cap : 1;
  r->lat_ns = calloc((size_t)r->cap, sizeof *r->lat_ns);
  if (!r->lat_ns) return -1;
  memset(r->lat_ns, 0, (size_t)r->cap * sizeof *r->lat_ns); /* touch: resident when locked */
  gd_rt_start(r, 0);
  return 0;
}

void gd_rt_start(gd_rt* r, int64_t phase_ns) {
  int64_t now = gd_mono_ns();
  int64_t d = (now / r->period_ns) * r->period_ns + phase_ns; /* the first wait: d + period */
  while (d + r->period_ns <= now) d += r->period_ns;
  r->deadline_ns = d;
}

void gd_rt_free(gd_rt* r) {
  free(r->lat_ns);
  r->lat_ns = NULL;
}

int64_t gd_rt_wait(gd_rt* r) {
  r->deadline_ns += r->period_ns;
  struct timespec ts = {(time_t)(r->deadline_ns / 1000000000),
                        (long)(r->deadline_ns % 1000000000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {
  }
  int64_t lat = gd_mono_ns() - r->deadline_ns;
  if (lat < 0) lat = 0;
  r->periods++;
  if (lat > r->period_ns) { /* missed: skip to the next future deadline, no catch-up burst */
    r->misses++;
    r->skipped += lat / r->period_ns;
    r->deadline_ns += (lat / r->period_ns) * r->period_ns;
  }
  if (lat > r->max_lat_ns) r->max_lat_ns = lat;
  if (r->n < r->cap) r->lat_ns[r->n++] = lat > INT32_MAX ? INT32_MAX : (int32_t)lat;
  return lat;
}

static int cmp_i32(const void* a, const void* b) {
  int32_t x = *(const int32_t*)a, y = *(const int32_t*)b;
  return (x > y) - (x < y);
}

void gd_rt_json(gd_rt* r, char* buf, size_t bufsz) {
  int64_t recount = 0;
  for (int64_t i = 0; i < r->n; i++) recount += r->lat_ns[i] > r->period_ns;
  qsort(r->lat_ns, (size_t)r->n, sizeof *r->lat_ns, cmp_i32);
  double p50 = r->n ? 1e-3 * r->lat_ns[r->n / 2] : 0;
  double p99 = r->n ? 1e-3 * r->lat_ns[(r->n * 99) / 100 < r->n ? (r->n * 99) / 100 : r->n - 1] : 0;
  snprintf(buf, bufsz,
           "  \"rt_period_us\": %.3f,\n  \"rt_periods\": %lld,\n  \"rt_deadline_misses\": %lld,\n"
           "  \"rt_misses_recounted_from_samples\": %lld,\n  \"rt_samples\": %lld,\n"
           "  \"rt_periods_skipped\": %lld,\n"
           "  \"rt_latency_p50_us\": %.3f,\n  \"rt_latency_p99_us\": %.3f,\n"
           "  \"rt_latency_max_us\": %.3f",
           1e-3 * (double)r->period_ns, (long long)r->periods, (long long)r->misses,
           (long long)recount, (long long)r->n, (long long)r->skipped, p50, p99, 1e-3 * (double)r->max_lat_ns);
}
