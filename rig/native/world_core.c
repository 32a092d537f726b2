/* The simulated world's sub-steps (rig.world.World.advance_to) in C, for the world of the tasks: the platform
 * fixed or following its set point (rig.world.FollowedPlatform), the arm (arm_core.c) and a hinged object
 * (rig.objects: the valve, the pendulum) held by the grasp coupling (rig.objects.GraspCoupling), or none.
 *
 * The followed platform's filter, the base's motion, the hinged object's grasp frame and step and the
 * grasp's spring-damper exist only here: rig.world calls the world's functions, rig.objects the exported
 * wrappers of the object's and the grasp's (hinge_grasp_motion, hinge_axial_torque, hinge_step_flat,
 * grasp_wrench_flat: the same static functions on a flat description, for the objects' own interfaces and
 * the world's path for other objects). The SO(3) maps mirror, operation for operation, rig.vec3's
 * rotation_vector / exp3 (used by the control and platform code); tests/rig/native compares them.
 * Frames and conventions are rig.world's: poses world -> frame as (p, R row-major), twists [v; w] in world
 * axes, wrenches [f; tau].
 */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "core.h"

#ifndef M_PI
#define M_PI 3.14159265358979323846 /* math.pi */
#endif

/* --- SO(3) ---------------------------------------------------------------------------------------------- */

/* The rotation vector of R (rig.vec3.rotation_vector, operation for operation: the angle by atan2, accurate
   to rounding at every angle; beyond a quarter turn the axis from the symmetric part of R). */
void so3_log(const double R[9], double out[3]) {
    double v[3] = {R[7] - R[5], R[2] - R[6], R[3] - R[1]}; /* 2 sin(t) times the axis */
    double cos_t = 0.5 * (R[0] + R[4] + R[8] - 1.0);
    double two_sin_t = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    double t = atan2(0.5 * two_sin_t, cos_t);
    if (cos_t >= 0.0) {
        double k = t < 1e-4 ? 0.5 + t * t / 12.0 : t / two_sin_t; /* t / (2 sin t) and its series */
        out[0] = k * v[0], out[1] = k * v[1], out[2] = k * v[2];
        return;
    }
    double one_minus_cos = 1.0 - cos_t;
    int k = (R[0] >= R[4] && R[0] >= R[8]) ? 0 : (R[4] >= R[8] ? 1 : 2); /* the largest n_k^2 >= 1/3 */
    double n_k = copysign(sqrt((R[4 * k] - cos_t) / one_minus_cos), v[k]);
    double s = t / (2.0 * one_minus_cos * n_k);
    for (int j = 0; j < 3; ++j) out[j] = s * (R[3 * k + j] + R[3 * j + k]);
    out[k] = t * n_k;
}

/* exp([w]x) (rig.vec3.exp3: Rodrigues, its Taylor series near 0). */
void so3_exp(const double w[3], double out[9]) {
    double x = w[0], y = w[1], z = w[2], t2 = x * x + y * y + z * z, a, b;
    if (t2 < 1e-12) {
        a = 1.0 - t2 / 6.0, b = 0.5 - t2 / 24.0;
    } else {
        double t = sqrt(t2);
        a = sin(t) / t, b = (1.0 - cos(t)) / t2;
    }
    out[0] = 1.0 - b * (y * y + z * z), out[1] = -a * z + b * x * y, out[2] = a * y + b * x * z;
    out[3] = a * z + b * x * y, out[4] = 1.0 - b * (x * x + z * z), out[5] = -a * x + b * y * z;
    out[6] = -a * y + b * x * z, out[7] = a * x + b * y * z, out[8] = 1.0 - b * (x * x + y * y);
}

/* --- the followed platform (rig.world.FollowedPlatform) ------------------------------------------------- */

/* The platform's state: p (3), R (9), v, w, a, alpha (3 each), t (s; NaN before the first sample), the
 * target's p (3) and R (9), t again in integer ns (a double: exact below 2^53 ns), and the set-point ramp
 * (a first-order hold between set points): from p (3), R (9), to p (3), R (9), the rotation vector
 * log(R_to R_from^T) (3), its start t0 (ns), its period (ns), active (0/1): PLATFORM_STATE doubles. */
enum {
    P_P = 0, P_R = 3, P_V = 12, P_W = 15, P_A = 18, P_ALPHA = 21, P_T = 24, P_TARGET_P = 25, P_TARGET_R = 28,
    P_T_NS = 37, H_FROM_P = 38, H_FROM_R = 41, H_TO_P = 50, H_TO_R = 53, H_W = 62, H_T0 = 65, H_PERIOD = 66,
    H_ACTIVE = 67, PLATFORM_STATE = 68
};

/* The ramp's set point at t_ns into p, R: from the previous set point to the newest over one period after
 * its arrival, linear in position, exp(s w) R_from in rotation, the newest itself once the period has passed
 * (what hil.system's FirstOrderHold.at_floats computed, operation for operation). 0 (nothing written) when
 * no ramp is active. */
int platform_hold_at(const double *s, double t_ns, double p[3], double R[9]) {
    if (s[H_ACTIVE] == 0.0) return 0;
    double f = (t_ns - s[H_T0]) / s[H_PERIOD];
    if (f >= 1.0) {
        memcpy(p, s + H_TO_P, 3 * sizeof(double));
        memcpy(R, s + H_TO_R, 9 * sizeof(double));
        return 1;
    }
    f = f > 0.0 ? f : 0.0;
    const double *pa = s + H_FROM_P, *pb = s + H_TO_P, *w = s + H_W;
    for (int i = 0; i < 3; ++i) p[i] = pa[i] + f * (pb[i] - pa[i]);
    double fw[3] = {f * w[0], f * w[1], f * w[2]}, E[9];
    so3_exp(fw, E);
    mm(E, s + H_FROM_R, R);
    return 1;
}

/* A new set point (p, R) arriving at t_ns, ramped to over period_ns from the set point held at t_ns (the
 * first one, with no ramp before it, is taken at once). The target is the ramp's from then on. */
void platform_ramp(double *s, int64_t t_ns, const double *p, const double *R, int64_t period_ns) {
    double from_p[3], from_R[9], E[9];
    if (!platform_hold_at(s, (double)t_ns, from_p, from_R)) {
        memcpy(from_p, p, 3 * sizeof(double));
        memcpy(from_R, R, 9 * sizeof(double));
    }
    memcpy(s + H_FROM_P, from_p, 3 * sizeof(double));
    memcpy(s + H_FROM_R, from_R, 9 * sizeof(double));
    memcpy(s + H_TO_P, p, 3 * sizeof(double));
    memcpy(s + H_TO_R, R, 9 * sizeof(double));
    mmt(R, from_R, E);
    so3_log(E, s + H_W);
    s[H_T0] = (double)t_ns, s[H_PERIOD] = (double)period_ns, s[H_ACTIVE] = 1.0;
    platform_hold_at(s, (double)t_ns, s + P_TARGET_P, s + P_TARGET_R);
}

/* Advance the critically damped second-order filter of natural frequency omega towards the target to time t
 * (s; t_ns the same in ns): one semi-implicit Euler step, the rotation on SO(3), the target the ramp's set
 * point at the step's start when a ramp is active; 1 if the state moved, 0 if t is not later. */
int platform_follow(double *s, double omega, double t, int64_t t_ns) {
    if (isnan(s[P_T])) {
        s[P_T] = t, s[P_T_NS] = (double)t_ns;
        return 0;
    }
    if (!(t > s[P_T])) return 0;
    platform_hold_at(s, s[P_T_NS], s + P_TARGET_P, s + P_TARGET_R);
    double h = t - s[P_T], k = omega * omega, c = 2.0 * omega, Rerr[9], e[3];
    double *p = s + P_P, *R = s + P_R, *v = s + P_V, *w = s + P_W, *a = s + P_A, *alpha = s + P_ALPHA;
    const double *p_t = s + P_TARGET_P;
    mmt(s + P_TARGET_R, R, Rerr);
    so3_log(Rerr, e);
    for (int i = 0; i < 3; ++i) {
        a[i] = k * (p_t[i] - p[i]) - c * v[i];
        alpha[i] = k * e[i] - c * w[i];
    }
    for (int i = 0; i < 3; ++i) {
        v[i] = v[i] + h * a[i];
        w[i] = w[i] + h * alpha[i];
    }
    for (int i = 0; i < 3; ++i) p[i] = p[i] + h * v[i];
    double hw[3] = {h * w[0], h * w[1], h * w[2]}, E[9];
    so3_exp(hw, E);
    mm(E, R, R);
    s[P_T] = t, s[P_T_NS] = (double)t_ns;
    return 1;
}

/* --- the arm's base on the platform --------------------------------------------------------------------- */

/* The base's state: p (3), R (9), v (3), w (3), moving (0/1): BASE_STATE doubles. */
enum { HISTORY_ROW = 13 };

enum { B_P = 0, B_R = 3, B_V = 12, B_W = 15, B_MOVING = 18, BASE_STATE = 19 };

/* arm_base's pose and velocity in the world from the platform's state and the mount (platform -> arm_base),
 * and the arm's effective gravity R_B^T (g - a_base) in arm_base axes. */
void base_motion(const double *platform, const double *mount_p, const double *mount_R, const double *g_world,
                 double *base, double *g_base) {
    const double *p_p = platform + P_P, *R_p = platform + P_R, *v_p = platform + P_V, *w = platform + P_W;
    const double *acc = platform + P_A, *alpha = platform + P_ALPHA;
    double r[3], wr[3], t1[3], t2[3], a_base[3], d[3];
    mv(R_p, mount_p, r);
    cross(w, r, wr);
    for (int i = 0; i < 3; ++i) base[B_P + i] = p_p[i] + r[i];
    mm(R_p, mount_R, base + B_R);
    for (int i = 0; i < 3; ++i) {
        base[B_V + i] = v_p[i] + wr[i];
        base[B_W + i] = w[i];
    }
    int moving = 0;
    for (int i = 0; i < 3; ++i) moving |= base[B_V + i] != 0.0 || base[B_W + i] != 0.0;
    base[B_MOVING] = moving;
    cross(alpha, r, t1);
    cross(w, wr, t2);
    for (int i = 0; i < 3; ++i) {
        a_base[i] = (acc[i] + t1[i]) + t2[i];
        d[i] = g_world[i] - a_base[i];
    }
    mtv(base + B_R, d, g_base);
}

/* --- the hinged object and the grasp (rig.objects) ------------------------------------------------------ */

typedef struct {
    double p[3], R[9];       /* world -> hinge frame */
    double axis_local[3];    /* the hinge axis, hinge frame (unit) */
    double axis[3];          /* the same in world axes */
    double grasp0[3];        /* the grasp point in the hinge frame at angle 0 (the grasp frame = the hinge
                                frame turned by the angle about the axis, at the turned point) */
    double weight[3];        /* m g of a point mass at the grasp point (world axes; zero for the valve) */
    double inertia, coulomb, viscous;
    int has_limits;
    double low, high;
} hinge_t;

typedef struct {
    double k_lin, d_lin, k_rot, d_rot;
    double rest_p[3], rest_R[9]; /* grasp frame -> attachment frame a (the tcp's pose at grasping) */
} grasp_t;

/* A hinge description (HINGE_DESCRIPTION doubles, world_set_object's layout) into o. */
static void hinge_read(hinge_t *o, const double *hinge) {
    memcpy(o->p, hinge, 3 * sizeof(double));
    memcpy(o->R, hinge + 3, 9 * sizeof(double));
    memcpy(o->axis_local, hinge + 12, 3 * sizeof(double));
    mv(o->R, o->axis_local, o->axis);
    memcpy(o->grasp0, hinge + 15, 3 * sizeof(double));
    memcpy(o->weight, hinge + 18, 3 * sizeof(double));
    o->inertia = hinge[21], o->coulomb = hinge[22], o->viscous = hinge[23];
    o->has_limits = hinge[24] != 0.0, o->low = hinge[25], o->high = hinge[26];
}

/* A grasp description (GRASP_DESCRIPTION doubles: k_lin, d_lin, k_rot, d_rot, rest p (3), rest R (9)). */
static void grasp_read(grasp_t *g, const double *grasp) {
    g->k_lin = grasp[0], g->d_lin = grasp[1], g->k_rot = grasp[2], g->d_rot = grasp[3];
    memcpy(g->rest_p, grasp + 4, 3 * sizeof(double));
    memcpy(g->rest_R, grasp + 7, 9 * sizeof(double));
}

/* The grasp frame at an angle: (p, R) in the world and the lever r from the hinge origin: the hinge frame
 * turned by the angle about the axis (Rodrigues), at the turned grasp point (rig.objects._HingedBody). */
static void grasp_frame(const hinge_t *o, double angle, double p[3], double R[9], double r[3]) {
    const double *u = o->axis_local;
    double s = sin(angle), c = cos(angle), v = 1.0 - c, p_l[3];
    double R_l[9] = {
        c + v * u[0] * u[0],        v * u[0] * u[1] - s * u[2], v * u[0] * u[2] + s * u[1],
        v * u[0] * u[1] + s * u[2], c + v * u[1] * u[1],        v * u[1] * u[2] - s * u[0],
        v * u[0] * u[2] - s * u[1], v * u[1] * u[2] + s * u[0], c + v * u[2] * u[2],
    };
    mv(R_l, o->grasp0, p_l);
    mv(o->R, p_l, r);
    for (int i = 0; i < 3; ++i) p[i] = o->p[i] + r[i];
    mm(o->R, R_l, R);
}

/* The grasp frame's twist at the hinge's rate: w = rate axis, v = w x r (world axes, v at the grasp
 * point). */
static void grasp_twist(const hinge_t *o, double rate, const double r[3], double v[3], double w[3]) {
    for (int i = 0; i < 3; ++i) w[i] = rate * o->axis[i];
    cross(w, r, v);
}

/* The spring-damper law (rig.objects.GraspCoupling): (f, tau), the wrench on the object at the attachment
 * point a = grasp @ rest, and the lever grasp point -> a:
 * f = k_lin (p_tcp - p_a) + d_lin (v_tcp - v_a), tau = k_rot log(R_tcp R_a^T) + d_rot (w_tcp - w_grasp). */
static void grasp_wrench(const grasp_t *g, const double p_t[3], const double R_t[9], const double v_t[3],
                         const double w_t[3], const double p_g[3], const double R_g[9], const double v_g[3],
                         const double w_g[3], double f[3], double tau[3], double lever[3]) {
    double p_a[3], R_a[9], v_a[3], t[3], E[9], e[3];
    mv(R_g, g->rest_p, lever);
    for (int i = 0; i < 3; ++i) p_a[i] = p_g[i] + lever[i];
    mm(R_g, g->rest_R, R_a);
    cross(w_g, lever, t);
    for (int i = 0; i < 3; ++i) v_a[i] = v_g[i] + t[i];
    for (int i = 0; i < 3; ++i) f[i] = g->k_lin * (p_t[i] - p_a[i]) + g->d_lin * (v_t[i] - v_a[i]);
    mmt(R_t, R_a, E);
    so3_log(E, e);
    for (int i = 0; i < 3; ++i) tau[i] = g->k_rot * e[i] + g->d_rot * (w_t[i] - w_g[i]);
}

/* The coupling's wrench on the object at its grasp point: [f; tau + lever x f]. */
static void object_wrench(const double f[3], const double tau[3], const double lever[3], double out[6]) {
    double t[3];
    cross(lever, f, t);
    for (int i = 0; i < 3; ++i) out[i] = f[i], out[3 + i] = tau[i] + t[i];
}

/* The torque of the wrench [f; tau] at the grasp point (lever r) about the hinge axis: a . (tau + r x f). */
static double axial_torque(const hinge_t *o, const double r[3], const double wrench[6]) {
    double rf[3];
    cross(r, wrench, rf);
    return o->axis[0] * (wrench[3] + rf[0]) + o->axis[1] * (wrench[4] + rf[1]) +
           o->axis[2] * (wrench[5] + rf[2]);
}

/* One semi-implicit Euler step of the hinge under the wrench [f; tau] at the grasp point (rig.objects'
 * module docstring): viscous friction implicit, Coulomb friction a velocity-level impulse, inelastic end
 * stops. state: angle, rate, stuck (0/1); r: the lever at the current angle. */
static void hinge_step(const hinge_t *o, double *state, const double r[3], double h, const double wrench[6]) {
    double theta = state[0], omega = state[1], J = o->inertia, rw[3];
    double axial = axial_torque(o, r, wrench);
    cross(r, o->weight, rw);
    double torque = axial + dot(o->axis, rw); /* + a . (r x m g), the point mass's gravity torque */
    double implicit = 1.0 + h * o->viscous / J;
    double omega_free = (omega + h * torque / J) / implicit;
    double friction_limit = h * o->coulomb / J / implicit; /* the largest rate change friction can cause */
    int stuck = fabs(omega_free) <= friction_limit;
    double omega_new = stuck ? 0.0 : omega_free - copysign(friction_limit, omega_free);
    double theta_new = theta + h * omega_new;
    if (o->has_limits && (theta_new < o->low || theta_new > o->high)) {
        theta_new = theta_new < o->low ? o->low : o->high;
        omega_new = 0.0;
    }
    state[0] = theta_new, state[1] = omega_new, state[2] = stuck;
}

/* --- the object and the grasp for rig.objects: the functions above on flat descriptions ---------------- */

/* The grasp frame's motion at (angle, rate) into out: p (3), R (9), v (3), w (3), the lever r from the
 * hinge origin (3), the hinge axis (3), world axes (HINGE_MOTION doubles). */
static void grasp_motion(const hinge_t *o, double angle, double rate, double *out) {
    grasp_frame(o, angle, out, out + 3, out + 18);
    grasp_twist(o, rate, out + 18, out + 12, out + 15);
    memcpy(out + 21, o->axis, 3 * sizeof(double));
}

/* The grasp frame's motion (grasp_motion's out) of a hinge (HINGE_DESCRIPTION doubles) at (angle, rate). */
void hinge_grasp_motion(const double *hinge, double angle, double rate, double *out) {
    hinge_t o;
    hinge_read(&o, hinge);
    grasp_motion(&o, angle, rate, out);
}

/* The torque about a hinge's axis of the wrench [f; tau] (6) at its grasp point at an angle. */
double hinge_axial_torque(const double *hinge, double angle, const double *wrench) {
    hinge_t o;
    double p[3], R[9], r[3];
    hinge_read(&o, hinge);
    grasp_frame(&o, angle, p, R, r);
    return axial_torque(&o, r, wrench);
}

/* One step of h seconds of a hinge under the wrench [f; tau] (6) at its grasp point: state (angle, rate,
 * stuck 0/1) in place, and the grasp frame's motion after it into motion (hinge_grasp_motion's out; the
 * objects' next grasp pose and twist without a second call). */
void hinge_step_flat(const double *hinge, double *state, double h, const double *wrench, double *motion) {
    hinge_t o;
    double p[3], R[9], r[3];
    hinge_read(&o, hinge);
    grasp_frame(&o, state[0], p, R, r);
    hinge_step(&o, state, r, h, wrench);
    grasp_motion(&o, state[0], state[1], motion);
}

/* The grasp's wrench (a GRASP_DESCRIPTION) for the tcp's and the grasp frame's motions (each p (3), R (9),
 * v (3), w (3), world axes) into out: f (3), tau (3), lever (3) (grasp_wrench), and the torque part
 * tau + lever x f of the wrench on the object at its grasp point (3) (GRASP_WRENCH doubles). */
void grasp_wrench_flat(const double *grasp, const double *tcp, const double *frame, double *out) {
    grasp_t g;
    double on_object[6];
    grasp_read(&g, grasp);
    grasp_wrench(&g, tcp, tcp + 3, tcp + 12, tcp + 15, frame, frame + 3, frame + 12, frame + 15, out, out + 3,
                 out + 6);
    object_wrench(out, out + 3, out + 6, on_object);
    memcpy(out + 9, on_object + 3, 3 * sizeof(double));
}

/* --- the world ------------------------------------------------------------------------------------------ */

typedef struct {
    arm_t *arm;
    double *arm_gravity, *arm_wrench; /* the arm's bound arrays (its effective gravity, its wrench buffer) */
    double mount_p[3], mount_R[9], g_world[3];
    int followed;
    double omega;
    double *platform, *base, *hinge_state; /* Python-owned state */
    double *history;                       /* a ring of history_capacity rows: t, the platform's p, R */
    int history_capacity;
    int64_t history_count;                 /* rows ever recorded */
    int has_hinge, grasped;
    hinge_t hinge;
    grasp_t grasp;
} world_t;

/* mount: p (3), R (9) of platform -> arm_base; g_world (3); followed: 1 for a followed platform (natural
 * frequency omega), 0 for a fixed one; the state arrays (platform: PLATFORM_STATE, base: BASE_STATE, the
 * hinge: angle, rate, stuck), the arm's gravity (3) and wrench buffer (6) it is bound to, and the ring of
 * the platform's poses for the cameras (history_capacity rows of HISTORY_ROW). */
world_t *world_new(arm_t *arm, double *arm_gravity, double *arm_wrench, const double *mount,
                   const double *g_world, int followed, double omega, double *platform, double *base,
                   double *hinge_state, double *history, int history_capacity) {
    if (history_capacity < 1) return NULL;
    world_t *w = calloc(1, sizeof *w);
    if (w == NULL) return NULL;
    w->arm = arm, w->arm_gravity = arm_gravity, w->arm_wrench = arm_wrench;
    memcpy(w->mount_p, mount, 3 * sizeof(double));
    memcpy(w->mount_R, mount + 3, 9 * sizeof(double));
    memcpy(w->g_world, g_world, 3 * sizeof(double));
    w->followed = followed, w->omega = omega;
    w->platform = platform, w->base = base, w->hinge_state = hinge_state;
    w->history = history, w->history_capacity = history_capacity;
    return w;
}

void world_free(world_t *w) { free(w); }

/* The object: none (has_hinge 0), or a hinge: p (3), R (9) world -> hinge frame, axis_local (3), grasp0 (3),
 * weight (3), inertia, coulomb, viscous, has_limits, low, high (27 doubles), grasped or not; the grasp:
 * k_lin, d_lin, k_rot, d_rot, rest p (3), rest R (9) (16 doubles). */
void world_set_object(world_t *w, int has_hinge, const double *hinge, int grasped, const double *grasp) {
    w->has_hinge = has_hinge, w->grasped = has_hinge && grasped;
    if (!has_hinge) return;
    hinge_read(&w->hinge, hinge);
    if (w->grasped) grasp_read(&w->grasp, grasp);
}

/* The tcp's pose and twist in the world (rig.world.World._tcp_floats): the arm's own motion in arm_base
 * moved by the base's pose, plus the base's motion when it moves. */
static void tcp_in_world(world_t *w, double p[3], double R[9], double v[3], double om[3]) {
    const double *b = w->base, *p_B = b + B_P, *R_B = b + B_R;
    double m[18];
    arm_tcp_motion(w->arm, m);
    mv(R_B, m, p);
    for (int i = 0; i < 3; ++i) p[i] += p_B[i];
    mv(R_B, m + 12, v);
    mv(R_B, m + 15, om);
    if (b[B_MOVING] != 0.0) {
        double d[3], t[3];
        for (int i = 0; i < 3; ++i) d[i] = p[i] - p_B[i];
        cross(b + B_W, d, t);
        for (int i = 0; i < 3; ++i) {
            v[i] = (v[i] + b[B_V + i]) + t[i];
            om[i] = om[i] + b[B_W + i];
        }
    }
    mm(R_B, m + 3, R);
}

/* Record the platform's pose now at time t in the history ring; the number of rows ever recorded. */
int64_t world_record(world_t *w, double t) {
    double *row = w->history + HISTORY_ROW * (w->history_count % w->history_capacity);
    row[0] = t;
    memcpy(row + 1, w->platform + P_P, 3 * sizeof(double));
    memcpy(row + 4, w->platform + P_R, 9 * sizeof(double));
    return ++w->history_count;
}

int64_t world_history_count(const world_t *w) { return w->history_count; }

/* The recorded platform pose nearest to t (s; the oldest of equally near ones) into out (t, p, R: a history
 * row), for the cameras: 0, or 1 if t is before the oldest row (less 1e-9 s) or more than lead s after the
 * newest (out[0], out[1] = the oldest and the newest row's time). */
int world_platform_pose(const world_t *w, double t, double lead, double *out) {
    int64_t count = w->history_count, capacity = w->history_capacity;
    int64_t rows = count < capacity ? count : capacity, first = count - rows;
    const double *oldest = w->history + HISTORY_ROW * (first % capacity);
    const double *newest = w->history + HISTORY_ROW * ((count - 1) % capacity);
    if (t < oldest[0] - 1e-9 || t > newest[0] + lead) {
        out[0] = oldest[0], out[1] = newest[0];
        return 1;
    }
    const double *best = oldest;
    double best_distance = fabs(oldest[0] - t);
    for (int64_t k = first + 1; k < count; ++k) {
        const double *row = w->history + HISTORY_ROW * (k % capacity);
        double distance = fabs(row[0] - t);
        if (distance < best_distance) best = row, best_distance = distance;
    }
    memcpy(out, best, HISTORY_ROW * sizeof(double));
    return 0;
}

/* The world's tcp now: p (3), R (9), v (3), w (3), world axes. */
void world_tcp(world_t *w, double *out) { tcp_in_world(w, out, out + 3, out + 12, out + 15); }

/* The ideal F/T reading now (rig.world.World.ft_wrench): the contact wrench at the tcp (the arm's wrench
 * buffer when contact, else none) plus the weight of the load beyond the sensor (mass, its com in the sensor
 * frame) in the arm's effective gravity, moved to the sensor's origin, in sensor axes: out = [f; tau]. The
 * sensor and the tcp are frames fixed to joints ft_joint and tcp_joint at placements (R (9), p (3)). */
void world_ft_wrench(world_t *w, int ft_joint, const double *ft_placement, int tcp_joint,
                     const double *tcp_placement, double mass, const double *com_local, int contact,
                     double *out) {
    double s[12], t[12], f[3] = {0.0, 0.0, 0.0}, m[3] = {0.0, 0.0, 0.0}, weight[3], com[3], force[3];
    double d[3], c1[3], c2[3], moment[3];
    arm_frame(w->arm, ft_joint, ft_placement, s); /* p_s (3), R_s (9) */
    arm_frame(w->arm, tcp_joint, tcp_placement, t);
    if (contact) {
        memcpy(f, w->arm_wrench, 3 * sizeof(double));
        memcpy(m, w->arm_wrench + 3, 3 * sizeof(double));
    }
    const double *p_s = s, *R_s = s + 3, *g = w->arm_gravity;
    for (int i = 0; i < 3; ++i) weight[i] = mass * g[i];
    mv(R_s, com_local, com);
    for (int i = 0; i < 3; ++i) com[i] = com[i] + p_s[i];
    for (int i = 0; i < 3; ++i) force[i] = f[i] + weight[i];
    for (int i = 0; i < 3; ++i) d[i] = t[i] - p_s[i];
    cross(d, f, c1);
    for (int i = 0; i < 3; ++i) d[i] = com[i] - p_s[i];
    cross(d, weight, c2);
    for (int i = 0; i < 3; ++i) moment[i] = (m[i] + c1[i]) + c2[i];
    mtv(R_s, force, out);
    mtv(R_s, moment, out + 3);
}

/* The base's motion and the arm's effective gravity from the platform's state now. */
void world_base_motion(world_t *w) {
    base_motion(w->platform, w->mount_p, w->mount_R, w->g_world, w->base, w->arm_gravity);
}

/* The grasp's wrench now and the hinge's step of h seconds under it (rig.world.World._substep's first half):
 * the wrench from the tcp's and the grasp frame's poses and twists, on the tcp (-[f; tau], arm_base axes)
 * into the arm's wrench buffer, on the object at its grasp point ([f; tau + lever x f]) into its step. */
static void grasp_and_hinge(world_t *w, double h) {
    double p_t[3], R_t[9], v_t[3], w_t[3], p_g[3], R_g[9], r[3], v_g[3], w_g[3], f[3], tau[3], lever[3];
    tcp_in_world(w, p_t, R_t, v_t, w_t);
    grasp_frame(&w->hinge, w->hinge_state[0], p_g, R_g, r);
    grasp_twist(&w->hinge, w->hinge_state[1], r, v_g, w_g);
    grasp_wrench(&w->grasp, p_t, R_t, v_t, w_t, p_g, R_g, v_g, w_g, f, tau, lever);
    double *wrench = w->arm_wrench, on_object[6];
    mtv(w->base + B_R, f, wrench);
    mtv(w->base + B_R, tau, wrench + 3);
    for (int i = 0; i < 6; ++i) wrench[i] = -wrench[i];
    object_wrench(f, tau, lever, on_object);
    hinge_step(&w->hinge, w->hinge_state, r, h, on_object);
}

/* Advance from t0_ns by span_ns in n sub-steps ending at t0 + span k / n (integer ns), each one
 * rig.world.World._substep: the grasped hinge and the arm under the grasp's wrench (opposite signs; the
 * ungrasped hinge under none), then the platform to the sub-step's end, the base's motion, and the
 * platform's pose into the history ring. 1 if the arm's state is still finite, else 0. */
int world_advance(world_t *w, int64_t t0_ns, int64_t span_ns, int n) {
    int64_t now = t0_ns;
    for (int k = 1; k <= n; ++k) {
        int64_t end = t0_ns + (span_ns * k) / n;
        double h = (double)(end - now) * 1e-9;
        if (w->grasped) {
            grasp_and_hinge(w, h);
        } else if (w->has_hinge) {
            double r[3], p_g[3], R_g[9], none[6] = {0, 0, 0, 0, 0, 0};
            grasp_frame(&w->hinge, w->hinge_state[0], p_g, R_g, r);
            hinge_step(&w->hinge, w->hinge_state, r, h, none);
        }
        arm_step(w->arm, h, w->grasped ? w->arm_wrench : NULL);
        now = end;
        double t_s = (double)end * 1e-9;
        if (w->followed && platform_follow(w->platform, w->omega, t_s, end)) world_base_motion(w);
        world_record(w, t_s);
    }
    return arm_finite(w->arm);
}
