/*
 * checkpoint.c -- a state's changing part in a file, and back (grind.h, "Checkpoints").
 *
 * The writer allocates nothing and uses only open/write/fsync/rename, so grind-processd
 * can call it in a child forked from its real-time loop (the child writes a copy-on-write
 * image of the z-buffer while the parent goes on cutting).  The reader checks everything
 * before it touches the state: size, magic, version, byte order, grid, checksum, finite
 * values.
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "grind/grind.h"
#include "internal.h"

#define CKP_MAGIC "GRINDCKP"
#define CKP_VERSION 1u
#define CKP_BOM 0x01020304u
#define CKP_HEADER 128
#define CKP_NDOUBLES (4 + 2 * 9 + 5)          /* see pack_scalars */
#define CKP_NINTS (4 + GRIND_WARN_COUNT)
#define CKP_SCALARS (8 * (CKP_NDOUBLES + CKP_NINTS))

typedef struct ckp_header {
  char magic[8];
  uint32_t version, bom;
  int32_t nx, ny;
  double dx, dy;
  int64_t step;
  int32_t pass_index, reserved;
  uint64_t tag;
  uint64_t payload;     /* bytes after the header, before the checksum */
} ckp_header;

static uint64_t fnv1a(uint64_t h, const void* p, size_t n) {
  const unsigned char* b = p;
  for (size_t i = 0; i < n; i++) h = (h ^ b[i]) * 1099511628211ull;
  return h;
}
#define FNV_OFFSET 1469598103934665603ull

static void output_pack(const grind_output* o, double* v) {
  v[0] = o->fn_N; v[1] = o->ft_N; v[2] = o->fx_N; v[3] = o->fy_N; v[4] = o->fz_N;
  v[5] = o->torque_Nm; v[6] = o->mrr_m3_per_s; v[7] = o->contact_deflection_m;
  v[8] = o->engaged_cells;
}

static void output_unpack(grind_output* o, const double* v) {
  o->fn_N = v[0]; o->ft_N = v[1]; o->fx_N = v[2]; o->fy_N = v[3]; o->fz_N = v[4];
  o->torque_Nm = v[5]; o->mrr_m3_per_s = v[6]; o->contact_deflection_m = v[7];
  o->engaged_cells = v[8];
}

/* The scalar part: the doubles, then the integers as int64. */
static void pack_scalars(const grind_state* s, unsigned char* buf) {
  double d[CKP_NDOUBLES];
  int64_t k[CKP_NINTS];
  d[0] = s->z_datum_m; d[1] = s->z_top_m; d[2] = s->removed_m3; d[3] = s->prev_x_m;
  output_pack(&s->raw, d + 4);
  output_pack(&s->out, d + 13);
  d[22] = s->prev_y_m; d[23] = s->prev_zeff_m; d[24] = s->prev_lift_m;
  d[25] = s->prev2_lift_m;               /* 0 in checkpoints written before it existed */
  d[26] = 0;                             /* spare */
  k[0] = s->trail_valid; k[1] = s->prev_dir; k[2] = s->step; k[3] = s->cells_swept;
  for (int i = 0; i < GRIND_WARN_COUNT; i++) k[4 + i] = s->warnings[i];
  memcpy(buf, d, sizeof d);
  memcpy(buf + sizeof d, k, sizeof k);
}

static int unpack_scalars(grind_state* s, const unsigned char* buf) {
  double d[CKP_NDOUBLES];
  int64_t k[CKP_NINTS];
  memcpy(d, buf, sizeof d);
  memcpy(k, buf + sizeof d, sizeof k);
  for (int i = 0; i < CKP_NDOUBLES; i++)
    if (!isfinite(d[i])) return -1;
  if (k[0] != 0 && k[0] != 1) return -1;
  if (k[1] < -1 || k[1] > 1 || k[2] < 0 || k[3] < 0) return -1;
  s->z_datum_m = d[0]; s->z_top_m = d[1]; s->removed_m3 = d[2]; s->prev_x_m = d[3];
  output_unpack(&s->raw, d + 4);
  output_unpack(&s->out, d + 13);
  s->prev_y_m = d[22]; s->prev_zeff_m = d[23]; s->prev_lift_m = d[24];
  s->prev2_lift_m = d[25];
  s->trail_valid = (int)k[0]; s->prev_dir = (int)k[1]; s->step = k[2]; s->cells_swept = k[3];
  for (int i = 0; i < GRIND_WARN_COUNT; i++) s->warnings[i] = k[4 + i];
  return 0;
}

static int write_all(int fd, const void* p, size_t n) {
  const char* c = p;
  while (n > 0) {
    ssize_t w = write(fd, c, n > (1u << 24) ? (1u << 24) : n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return -1;
    c += w;
    n -= (size_t)w;
  }
  return 0;
}

static int read_all(int fd, void* p, size_t n) {
  char* c = p;
  while (n > 0) {
    ssize_t r = read(fd, c, n > (1u << 24) ? (1u << 24) : n);
    if (r < 0 && errno == EINTR) continue;
    if (r <= 0) return -1;
    c += r;
    n -= (size_t)r;
  }
  return 0;
}

int grind_checkpoint_write(const grind_model* m, const grind_state* s,
                           const grind_checkpoint_info* info, const char* path, char* err,
                           size_t errsz) {
  if (!m || !s || !path)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_checkpoint_write: NULL argument");
  char tmp[4096];
  if ((size_t)snprintf(tmp, sizeof tmp, "%s.tmp", path) >= sizeof tmp)
    return grind_fail(err, errsz, GRIND_EINVAL, "%s: path too long", path);
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  unsigned char head[CKP_HEADER];
  memset(head, 0, sizeof head);
  ckp_header h;
  memset(&h, 0, sizeof h);
  memcpy(h.magic, CKP_MAGIC, 8);
  h.version = CKP_VERSION;
  h.bom = CKP_BOM;
  h.nx = m->nx;
  h.ny = m->ny;
  h.dx = m->cfg.dx_m;
  h.dy = m->cfg.dy_m;
  if (info) {
    h.step = info->step;
    h.pass_index = info->pass_index;
    h.tag = info->tag;
  }
  h.payload = CKP_SCALARS + cells * sizeof(float);
  memcpy(head, &h, sizeof h);
  unsigned char scal[CKP_SCALARS];
  pack_scalars(s, scal);
  uint64_t sum = fnv1a(FNV_OFFSET, head, sizeof head);
  sum = fnv1a(sum, scal, sizeof scal);
  sum = fnv1a(sum, s->z, cells * sizeof(float));

  int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    return grind_fail(err, errsz, GRIND_EIO, "%s: cannot create: %s", tmp, strerror(errno));
  int bad = write_all(fd, head, sizeof head) || write_all(fd, scal, sizeof scal) ||
            write_all(fd, s->z, cells * sizeof(float)) || write_all(fd, &sum, sizeof sum) ||
            fsync(fd) != 0;
  int e = errno;
  if (close(fd) != 0 && !bad) {
    bad = 1;
    e = errno;
  }
  if (bad || rename(tmp, path) != 0) {
    if (!bad) e = errno;
    unlink(tmp);
    return grind_fail(err, errsz, GRIND_EIO, "%s: write failed: %s", path, strerror(e));
  }
  return GRIND_OK;
}

int grind_checkpoint_read(const grind_model* m, grind_state* s, grind_checkpoint_info* info,
                          const char* path, char* err, size_t errsz) {
  if (!m || !s || !path)
    return grind_fail(err, errsz, GRIND_EINVAL, "grind_checkpoint_read: NULL argument");
  size_t cells = (size_t)m->nx * (size_t)m->ny;
  size_t want = CKP_HEADER + CKP_SCALARS + cells * sizeof(float) + sizeof(uint64_t);
  int fd = open(path, O_RDONLY | O_CLOEXEC);
  if (fd < 0) return grind_fail(err, errsz, GRIND_EIO, "%s: cannot open: %s", path, strerror(errno));
  struct stat st;
  unsigned char head[CKP_HEADER];
  ckp_header h;
  int rc = GRIND_OK;
  unsigned char* body = NULL;
  if (fstat(fd, &st) != 0 || st.st_size < CKP_HEADER || read_all(fd, head, sizeof head) != 0) {
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: not a checkpoint (shorter than its %d-byte header)",
                    path, CKP_HEADER);
    goto done;
  }
  memcpy(&h, head, sizeof h);
  if (memcmp(h.magic, CKP_MAGIC, 8) != 0) {
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: not a libgrind checkpoint (no GRINDCKP magic)", path);
    goto done;
  }
  if (h.version != CKP_VERSION || h.bom != CKP_BOM) {
    rc = grind_fail(err, errsz, GRIND_EIO,
                    "%s: checkpoint version %u / byte order 0x%08x; this libgrind reads "
                    "version %u, byte order 0x%08x", path, h.version, h.bom, CKP_VERSION, CKP_BOM);
    goto done;
  }
  if (h.nx != m->nx || h.ny != m->ny || h.dx != m->cfg.dx_m || h.dy != m->cfg.dy_m) {
    rc = grind_fail(err, errsz, GRIND_EIO,
                    "%s: made for a %d x %d grid (dx %.17g m, dy %.17g m); this run's is "
                    "%d x %d (dx %.17g m, dy %.17g m)", path, h.nx, h.ny, h.dx, h.dy, m->nx,
                    m->ny, m->cfg.dx_m, m->cfg.dy_m);
    goto done;
  }
  if ((uint64_t)st.st_size != want || h.payload != want - CKP_HEADER - sizeof(uint64_t)) {
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: %lld bytes; a checkpoint of this grid has %zu "
                    "(truncated or padded)", path, (long long)st.st_size, want);
    goto done;
  }
  body = malloc(want - CKP_HEADER);
  if (!body) {
    rc = grind_fail(err, errsz, GRIND_ENOMEM, "%s: out of memory (%zu bytes)", path, want);
    goto done;
  }
  if (read_all(fd, body, want - CKP_HEADER) != 0) {
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: read failed: %s", path, strerror(errno));
    goto done;
  }
  uint64_t sum = fnv1a(FNV_OFFSET, head, sizeof head);
  sum = fnv1a(sum, body, want - CKP_HEADER - sizeof sum);
  uint64_t stored;
  memcpy(&stored, body + want - CKP_HEADER - sizeof stored, sizeof stored);
  if (sum != stored) {
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: checksum mismatch (the file is corrupted)", path);
    goto done;
  }
  const float* z = (const float*)(body + CKP_SCALARS);
  for (size_t i = 0; i < cells; i++)
    if (!isfinite(z[i])) {
      rc = grind_fail(err, errsz, GRIND_EIO, "%s: height %zu is not finite", path, i);
      goto done;
    }
  grind_state tmp = *s;
  if (unpack_scalars(&tmp, body) != 0) {
    rc = grind_fail(err, errsz, GRIND_EIO, "%s: a state value is not finite or out of range", path);
    goto done;
  }
  *s = tmp;   /* same pointers; scalars from the file */
  memcpy(s->z, z, cells * sizeof(float));
  if (info) {
    info->step = h.step;
    info->pass_index = h.pass_index;
    info->reserved = 0;
    info->tag = h.tag;
  }
done:
  free(body);
  close(fd);
  return rc;
}
