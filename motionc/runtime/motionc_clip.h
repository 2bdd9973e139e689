/* motionc runtime: runs the generated per-frame HQP step (motionc_step.c) over mocap frames.
 *
 * Units and frames: joint positions in rad, in the order of the robot's active joints (see the
 * bundle README); targets in the robot's root (pelvis) frame, metres; dt in seconds.
 * A target row has 30 values: left wrist position (3), left wrist rotation (9, column-major),
 * right wrist position (3), right wrist rotation (9, column-major), left elbow position (3),
 * right elbow position (3).
 */
#ifndef MOTIONC_CLIP_H
#define MOTIONC_CLIP_H

#ifdef __cplusplus
extern "C" {
#endif

#include "motionc_layout.h" /* MOTIONC_TARGET_SIZE and the offsets of each task in a frame */

typedef struct motionc_workspace motionc_workspace;

/* Error codes (negative; 0 is success). On MOTIONC_EINVAL no output array was written. */
#define MOTIONC_OK 0
#define MOTIONC_ENOMEM (-1)  /* out of memory */
#define MOTIONC_EINVAL (-2)  /* an argument is invalid: a NULL pointer, dt or vscale not finite or <= 0,
                                n_frames < 0, a non-finite q (or q0) */

/* A one-line English description of an error code of this API (never NULL). */
const char* motionc_strerror(int code);

/* Number of active joints the step solves for. */
int motionc_nq(void);

/* Allocate the work memory of one solver instance (call before the control loop, not in it).
 * Returns NULL when out of memory. One workspace per thread: a workspace is not thread-safe, and
 * allocating workspaces is not thread-safe either (allocate them all before starting threads). */
motionc_workspace* motionc_alloc(void);
void motionc_free(motionc_workspace* ws);

/* One mocap frame: from q (the configuration at the start of the frame) towards `target`, with
 * joint limits and velocity limits |q_next - q| <= vmax * dt * vscale held exactly. No allocation.
 * Returns 0 on success; MOTIONC_EINVAL (q_next untouched) if ws, q, target or q_next is NULL, dt or
 * vscale is not finite or <= 0, or q or target holds a non-finite value; a positive value if a QP
 * solver could not be set up (q_next is then undefined). */
int motionc_solve_frame(motionc_workspace* ws, const double* q, const double* target, double dt,
                        double vscale, double* q_next);

/* A whole clip: q_out[k*nq ..] = configuration after frame k, starting from q0.
 * targets has n_frames rows of MOTIONC_TARGET_SIZE values. A frame whose step fails (a QP solver
 * setup failure, a non-finite target or a non-finite result) holds the previous configuration; status[k] (if status is
 * not NULL) is 1 for such frames, else 0; slack[k] (if not NULL) the collision slack of frame k. Returns the number of
 * such frames; MOTIONC_ENOMEM when out of memory; MOTIONC_EINVAL (nothing written) if n_frames < 0, dt or vscale is
 * not finite or <= 0, q0 holds a non-finite value, or q0, targets or q_out is NULL while n_frames > 0. */
int motionc_run_clip(int n_frames, double dt, double vscale, const double* q0, const double* targets,
                     double* q_out, int* status, double* slack);

/* The largest slack (m) the last motionc_solve_frame gave a collision constraint: 0 when every
 * collision pair kept its minimum distance as the velocity damper asks; > 0 only as a last resort. */
double motionc_last_slack(const motionc_workspace* ws);

/* Root-frame poses of n_frames configurations q (n_frames x nq): per frame MOTIONC_TARGET_SIZE
 * values in the target layout (motionc_layout.h), so a pose row compares with a target row.
 * Returns 0 on success; MOTIONC_EINVAL (nothing written) if n_frames < 0 or q or out is NULL while
 * n_frames > 0; MOTIONC_ENOMEM when out of memory; 1 if an evaluation failed. */
int motionc_fk_frames(int n_frames, const double* q, double* out);

#ifdef __cplusplus
}
#endif
#endif
