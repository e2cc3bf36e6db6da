/*
 * gd_wire.h -- the co-simulation's messages and the library's structs: packing, and the
 * checks every received message passes before use (untrusted input: finite values,
 * physical ranges, a consistent segment; a refused one is counted, never used).
 *
 * axis_state_t carries a grind_setpoint (grind/source.h) and what grind_loop_begin made
 * of it (grind_seen), so the process daemon needs to know nothing of where the setpoints
 * come from; process_force_t carries a step's grind_output twice (filtered and raw).
 */
#ifndef GD_WIRE_H
#define GD_WIRE_H

#include "grind/loop.h"
#include "grind/source.h"
#include "grindmsg_axis_state_t.h"
#include "grindmsg_process_force_t.h"

_Static_assert(GRIND_OUT_N == 9, "process_force_t.lcm's arrays hold GRIND_OUT_N doubles");

/* Physical ranges a message must lie in (generous: they catch garbage, not physics). */
#define GD_MAX_ABS_POS_M 10.0
#define GD_MAX_OMEGA 1e5
#define GD_MAX_COMPLIANCE 1e-3
#define GD_MAX_ENERGY_SCALE 1e3
#define GD_MAX_ABS_FORCE_N 1e7

/* The axis state of `step`: the setpoint, what the process is to see, the wheel angle at
 * the step's start; seq and flags for the caller to set (0 here). */
void gd_axis_pack(grindmsg_axis_state_t* a, int64_t step, const grind_setpoint* sp,
                  const grind_seen* seen, double wheel_angle_rad);
/* 0 when every value is finite and in range and the segment holds the step. */
int gd_axis_check(const grindmsg_axis_state_t* a);
/* The pose the process cuts at step j of an axis state's path: the commanded path
 * (grind_setpoint_path) moved by the state's deviation from its own commanded pose (the
 * effects and the structure, held).  At j == a->step the real-time process daemon gets
 * the same pose for every step of a period as a lockstep run would at the period's first
 * (lockstep itself cuts at the state's pose exactly). */
void gd_axis_pose_at(const grindmsg_axis_state_t* a, int64_t j, grind_pose* p);

/* The answer to step `step`: status, the state's outputs, the removed volume. */
void gd_force_pack(grindmsg_process_force_t* f, int64_t step, int64_t segment_start,
                   int status, const grind_state* s);
/* 0 when every value is finite and in range. */
int gd_force_check(const grindmsg_process_force_t* f);

#endif /* GD_WIRE_H */
