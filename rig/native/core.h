/* What the compiled core's two parts share (arm_core.c: the arm; world_core.c: the world around it):
 * 3-vector and row-major 3x3 algebra, and the arm's entry points the world calls. */
#ifndef VMS_HIL_CORE_H
#define VMS_HIL_CORE_H

#include <string.h>

#define MAX_DOF 12

/* --- 3-vector algebra ----------------------------------------------------------------------------------- */

static inline void cross(const double a[3], const double b[3], double out[3]) {
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2], z = a[0] * b[1] - a[1] * b[0];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

static inline void mv(const double R[9], const double x[3], double out[3]) { /* R x */
    double a = R[0] * x[0] + R[1] * x[1] + R[2] * x[2];
    double b = R[3] * x[0] + R[4] * x[1] + R[5] * x[2];
    double c = R[6] * x[0] + R[7] * x[1] + R[8] * x[2];
    out[0] = a;
    out[1] = b;
    out[2] = c;
}

static inline void mtv(const double R[9], const double x[3], double out[3]) { /* R^T x */
    double a = R[0] * x[0] + R[3] * x[1] + R[6] * x[2];
    double b = R[1] * x[0] + R[4] * x[1] + R[7] * x[2];
    double c = R[2] * x[0] + R[5] * x[1] + R[8] * x[2];
    out[0] = a;
    out[1] = b;
    out[2] = c;
}

static inline void mm(const double A[9], const double B[9], double out[9]) { /* A B */
    double C[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            C[3 * i + j] = A[3 * i] * B[j] + A[3 * i + 1] * B[3 + j] + A[3 * i + 2] * B[6 + j];
    memcpy(out, C, sizeof C);
}

static inline void mmt(const double A[9], const double B[9], double out[9]) { /* A B^T */
    double C[9];
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
            C[3 * i + j] = A[3 * i] * B[3 * j] + A[3 * i + 1] * B[3 * j + 1] + A[3 * i + 2] * B[3 * j + 2];
    memcpy(out, C, sizeof C);
}

static inline double dot(const double a[3], const double b[3]) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* --- the chain of revolute joints (arm_core.c), shared with fdc_core.c -------------------------------------- */

typedef struct {
    double R[9];
    double p[3];
} placement_t;

typedef struct {
    int n;
    int parent[MAX_DOF];         /* index of the parent joint, -1: the base */
    placement_t joint[MAX_DOF];  /* parent joint frame -> joint frame at q = 0 */
    double axis[MAX_DOF][3];     /* the revolute axis, unit, joint frame */
    double mass[MAX_DOF];
    double h[MAX_DOF][3];        /* first moment of mass, mass * com, joint frame */
    double inertia[MAX_DOF][9];  /* rotational inertia about the joint origin, joint frame */
    /* constants of crba_local's composite inertias (a revolute joint's translation is fixed), computed once
       with crba_local's own operations: the subtree's mass, m p and m [p]x[p]x of each joint */
    double composite_mass[MAX_DOF];
    double composite_mp[MAX_DOF][3];
    double composite_mPP[MAX_DOF][9];
    int rotation_is_rodrigues[MAX_DOF]; /* the fixed rotation the identity, the axis x, y or z (chain_new) */
} chain_t;

/* The kinematics of one configuration: each joint's placement in its parent and in the base. */
typedef struct {
    placement_t local[MAX_DOF];
    placement_t base[MAX_DOF];
} kinematics_t;

/* The spatial inertia (mass m, first moment h, rotational inertia I about the origin) times a motion:
 * f = m v - h x w, n = I w + h x v. */
static inline void inertia_times(double m, const double h[3], const double I[9], const double v[6], double out[6]) {
    double hw[3], hv[3], Iw[3];
    cross(h, v + 3, hw);
    cross(h, v, hv);
    mv(I, v + 3, Iw);
    for (int k = 0; k < 3; ++k) {
        out[k] = m * v[k] - hw[k];
        out[3 + k] = Iw[k] + hv[k];
    }
}

void chain_kinematics(const chain_t *c, const double *q, kinematics_t *k);
void crba_local(const chain_t *c, const placement_t *local, double *M);
int cholesky_factor(int n, double *M, const double *armature);
void cholesky_substitute(int n, const double *L, double *b, int m);

typedef struct arm arm_t;
void arm_step(arm_t *a, double h, const double *wrench);
void arm_tcp_motion(arm_t *a, double *out);
void arm_frame(arm_t *a, int j, const double *placement, double *out);
int arm_finite(const arm_t *a);

void so3_log(const double R[9], double out[3]); /* world_core.c */
void so3_exp(const double w[3], double out[9]); /* world_core.c */

#endif
