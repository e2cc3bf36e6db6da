/*
 * checkpoints.c -- grind-processd's surface checkpoints and --resume (procd.h).
 *
 * At the start of every segment, before its rebase, the whole process state goes to
 * DIR/stroke-NNNN.ckpt (grind_checkpoint_write: atomic, checksummed; NNNN the segment's
 * index, the step in the header); the newest --keep-checkpoints are kept (0: all, which
 * the co-simulation front end uses for its per-stroke surfaces).  When the run
 * configuration asks for checkpoint.every_steps N (a source without strokes, a long
 * one), every N-th step gets DIR/stroke-NNNN-step-SSSSSSSSSSSS.ckpt as well, only the
 * newest of these kept.  In lockstep the write
 * is inline; in real time a forked child writes a copy-on-write image while the loop goes
 * on (a checkpoint still being written when the next is due is skipped, counted).  A
 * daemon started with --resume loads the newest checkpoint in DIR (it must carry this run
 * configuration's hash) and announces a run_control_t RESUME with its step until the
 * dynamics daemon, which keeps a snapshot at the same steps, rolls back to it and sends
 * that step: the run goes on on the same surface, and in lockstep ends bit for bit as an
 * uninterrupted one.
 */
#define _POSIX_C_SOURCE 200809L
#include <dirent.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "procd.h"

/* The checkpoint at a segment's start (step < 0), or inside it at step. */
static void ckpt_path(char* buf, size_t n, const char* dir, int index, int64_t step) {
  if (step < 0) snprintf(buf, n, "%s/stroke-%04d.ckpt", dir, index);
  else snprintf(buf, n, "%s/stroke-%04d-step-%012lld.ckpt", dir, index, (long long)step);
}

/* Writes the checkpoint (the state step starts from) and removes what falls out of the
 * kept window; 0 or -1 with a message on stderr. */
static int write_now(const procd* d, int64_t step, int index) {
  char path[600], err[800];
  int periodic = step != d->seg_start;
  ckpt_path(path, sizeof path, d->ck.dir, index, periodic ? step : -1);
  grind_checkpoint_info info = {step, index, 0, d->config_hash};
  if (grind_checkpoint_write(&d->model, d->state, &info, path, err, sizeof err) < 0) {
    fprintf(stderr, NAME ": warning: checkpoint not written: %s\n", err);
    return -1;
  }
  if (d->ck.last_periodic[0]) unlink(d->ck.last_periodic); /* superseded by this one */
  if (!periodic && d->ck.keep > 0 && index - d->ck.keep >= 0) {
    ckpt_path(path, sizeof path, d->ck.dir, index - d->ck.keep, -1);
    unlink(path);
  }
  return 0;
}

/* Where the last periodic checkpoint went (to be removed by the next one). */
static void note_periodic(procd* d, int64_t step, int index) {
  if (step == d->seg_start) d->ck.last_periodic[0] = 0;
  else ckpt_path(d->ck.last_periodic, sizeof d->ck.last_periodic, d->ck.dir, index, step);
}

void ckpt_reap(procd* d, int wait) {
  ckpts* c = &d->ck;
  if (c->child <= 0) return;
  int st;
  pid_t r = waitpid(c->child, &st, wait ? 0 : WNOHANG);
  if (r == 0) return;
  if (r == c->child && WIFEXITED(st) && WEXITSTATUS(st) == 0) {
    c->written++;
    c->last_index = c->child_index;
  } else {
    c->failed++;
  }
  c->child = 0;
}

void ckpt_take(procd* d, int64_t step, int index) {
  ckpts* c = &d->ck;
  if (!c->dir) return;
  if (!d->rt) {
    if (write_now(d, step, index) == 0) {
      c->written++;
      c->last_index = index;
      note_periodic(d, step, index);
    } else {
      c->failed++;
    }
    return;
  }
  ckpt_reap(d, 0);
  if (c->child > 0) { /* the previous one is still being written */
    c->skipped++;
    return;
  }
  int64_t t0 = gd_mono_ns();
  pid_t child = fork();
  if (child == 0) /* the child: SCHED_OTHER (SCHED_RESET_ON_FORK), no LCM, only file calls */
    _exit(write_now(d, step, index) == 0 ? 0 : 1);
  int64_t dt = gd_mono_ns() - t0;
  if (dt > c->fork_ns_max) c->fork_ns_max = dt;
  if (child < 0) {
    c->failed++;
    return;
  }
  c->child = child;
  c->child_index = index;
  note_periodic(d, step, index); /* the child removes the one before */
}

/* The newest checkpoint in dir (the latest segment; in it the latest step), or -1 when
 * there is none. */
static int newest(const char* dir, char* path, size_t n) {
  DIR* dp = opendir(dir);
  if (!dp) return -1;
  int best = -1;
  long long best_step = -1;
  struct dirent* e;
  while ((e = readdir(dp))) {
    const char* nm = e->d_name;
    if (strncmp(nm, "stroke-", 7) != 0 || nm[7] < '0' || nm[7] > '9') continue;
    char* end;
    long k = strtol(nm + 7, &end, 10);
    long long st = -1;
    if (!strncmp(end, "-step-", 6) && end[6] >= '0' && end[6] <= '9') st = strtoll(end + 6, &end, 10);
    if (strcmp(end, ".ckpt") != 0 || k >= 1000000) continue;
    if (k > best || (k == best && st > best_step)) {
      best = (int)k;
      best_step = st;
    }
  }
  closedir(dp);
  if (best >= 0) ckpt_path(path, n, dir, best, best_step);
  return best;
}

/* --resume: the newest checkpoint, or the initial surface when there is none yet; 0, or
 * GRIND_EIO with a message (a checkpoint that is not this run's is refused). */
int ckpt_resume(procd* d, char* err, size_t errsz) {
  char path[600], e2[800];
  grind_checkpoint_info info;
  d->resuming = 1;
  if (newest(d->ck.dir, path, sizeof path) < 0) {
    fprintf(stderr, NAME ": --resume: no checkpoint in %s: starting from the initial "
            "surface\n", d->ck.dir);
    return 0;
  }
  if (grind_checkpoint_read(&d->model, d->state, &info, path, e2, sizeof e2) < 0) {
    snprintf(err, errsz, "--resume: %s", e2);
    return GRIND_EIO;
  }
  if (info.tag != d->config_hash) {
    snprintf(err, errsz, "--resume: %s was written for another run configuration (hash "
             "%016llx; %s has %016llx)", path, (unsigned long long)info.tag,
             d->opt.conf_path, (unsigned long long)d->config_hash);
    return GRIND_EIO;
  }
  d->resume_step = d->next_step = info.step;
  d->resume_index = info.pass_index;
  d->seg_index = info.pass_index - 1; /* the segment's start: it is begun again */
  d->ck.last_index = info.pass_index;
  snprintf(d->resumed_from, sizeof d->resumed_from, "%s", path);
  fprintf(stderr, NAME ": resuming from %s (stroke %d, step %lld)\n", path, info.pass_index,
          (long long)info.step);
  return 0;
}
