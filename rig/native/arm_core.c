/* The simulated arm's 1 kHz core: rigid-body dynamics of a serial chain of revolute joints (Featherstone's
 * RNEA and CRBA, a Cholesky solve for the forward dynamics), the tcp's kinematics, the servoJ reference
 * and the joint loop of rig.arm.sim, in C.
 *
 * The code knows no robot: the chain (joint placements, axes, inertias) comes from a Pinocchio model and
 * the arm's gains and limits from rig.arm.sim.SimulatedArm, at construction (rig/native/__init__.py).
 * Conventions are Pinocchio's: spatial vectors [linear; angular] in the joint's local frame at its origin,
 * a placement (R, p) maps child coordinates to parent coordinates (x_parent = R x_child + p), rotation
 * matrices row-major, gravity entering as the base's acceleration -g.
 *
 * Compiled at first use by rig/native/__init__.py (gcc -O2 -ffp-contract=off: no fused multiply-adds, so
 * the results are the same double-precision operations on every x86-64 machine); this file at -O3 (the
 * pragma below: vectorised and unrolled loops, still no reassociation and no contraction, so the same
 * operations in the same order: the bits do not change).
 *
 * What the 1 kHz step saves keeps every floating-point operation's operands and order: the chain's
 * constants computed once (chain_new), the joint velocities the tcp's motion computed reused at the same
 * state, the six-joint chain's loops with constant bounds, and no product with a matrix known to be the
 * identity (joint_placement says why that product is exact).
 */
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC optimize("O3")
#endif
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core.h"


/* --- spatial algebra (6-vectors [linear; angular]) ------------------------------------------------------ */

/* The placement of joint i relative to its parent at angle q: the fixed placement, then the rotation by q
 * about the joint axis (Rodrigues). With the fixed rotation the identity and the axis a unit x, y or z
 * (rotation_is_rodrigues), the product is Rodrigues' matrix itself, bit for bit, at a finite q: each of its
 * entries is co + (+0), co + v, +0 +/- (a zero) = +0 or +0 +/- s, never -0 (v = 1 - co >= +0, and the cosine
 * of a double is never zero), and 1 x + (+-0) + (+-0) is x for a finite x that is not -0. */
static inline __attribute__((always_inline)) void joint_placement(const chain_t *c, int i, double q,
                                                                  placement_t *out) {
    const double *a = c->axis[i];
    double s = sin(q), co = cos(q), v = 1.0 - co;
    double Rq[9] = {
        co + v * a[0] * a[0],        v * a[0] * a[1] - s * a[2], v * a[0] * a[2] + s * a[1],
        v * a[0] * a[1] + s * a[2],  co + v * a[1] * a[1],       v * a[1] * a[2] - s * a[0],
        v * a[0] * a[2] - s * a[1],  v * a[1] * a[2] + s * a[0], co + v * a[2] * a[2],
    };
    if (c->rotation_is_rodrigues[i] && isfinite(q))
        memcpy(out->R, Rq, sizeof Rq);
    else
        mm(c->joint[i].R, Rq, out->R);
    memcpy(out->p, c->joint[i].p, sizeof out->p);
}

/* A motion of the parent frame seen in the child frame (Pinocchio's SE3::actInv on a Motion):
 * w_c = R^T w_p, v_c = R^T (v_p + w_p x p). */
static inline __attribute__((always_inline)) void motion_to_child(const placement_t *X, const double m[6], double out[6]) {
    double t[3];
    cross(m + 3, X->p, t);
    t[0] += m[0];
    t[1] += m[1];
    t[2] += m[2];
    mtv(X->R, t, out);
    mtv(X->R, m + 3, out + 3);
}

/* A force of the child frame seen in the parent frame (SE3::act on a Force):
 * f_p = R f_c, n_p = R n_c + p x f_p. */
static inline __attribute__((always_inline)) void force_to_parent(const placement_t *X, const double f[6], double out[6]) {
    double fp[3], np[3], t[3];
    mv(X->R, f, fp);
    mv(X->R, f + 3, np);
    cross(X->p, fp, t);
    out[0] = fp[0];
    out[1] = fp[1];
    out[2] = fp[2];
    out[3] = np[0] + t[0];
    out[4] = np[1] + t[1];
    out[5] = np[2] + t[2];
}

/* --- the chain ------------------------------------------------------------------------------------------ */

/* A chain of n revolute joints. parent: n ints (-1 the base, else < i); joint_R (n x 9, row-major), joint_p
 * (n x 3): the placements at q = 0; axis: n x 3; mass: n; com: n x 3 (joint frame); inertia_com: n x 9, the
 * rotational inertia about the com. NULL if n is out of range or a parent index is invalid. */
chain_t *chain_new(int n, const int *parent, const double *joint_R, const double *joint_p, const double *axis,
                   const double *mass, const double *com, const double *inertia_com) {
    if (n < 1 || n > MAX_DOF) return NULL;
    chain_t *c = calloc(1, sizeof *c);
    if (c == NULL) return NULL;
    c->n = n;
    for (int i = 0; i < n; ++i) {
        if (parent[i] < -1 || parent[i] >= i) {
            free(c);
            return NULL;
        }
        c->parent[i] = parent[i];
        memcpy(c->joint[i].R, joint_R + 9 * i, 9 * sizeof(double));
        memcpy(c->joint[i].p, joint_p + 3 * i, 3 * sizeof(double));
        memcpy(c->axis[i], axis + 3 * i, 3 * sizeof(double));
        double m = mass[i];
        const double *x = com + 3 * i;
        c->mass[i] = m;
        const double *R = c->joint[i].R, *a = c->axis[i];
        int identity = 1, unit_axis = 0;
        for (int k = 0; k < 9; ++k) identity &= R[k] == (k % 4 == 0 ? 1.0 : 0.0);
        for (int k = 0; k < 3; ++k) /* exactly e_k: a 1.0 and two +0.0 */
            unit_axis |= a[k] == 1.0 && a[(k + 1) % 3] == 0.0 && !signbit(a[(k + 1) % 3]) &&
                         a[(k + 2) % 3] == 0.0 && !signbit(a[(k + 2) % 3]);
        c->rotation_is_rodrigues[i] = identity && unit_axis;
        for (int k = 0; k < 3; ++k) c->h[i][k] = m * x[k];
        /* about the origin (parallel axes): I_o = I_com + m (|c|^2 E - c c^T) */
        double xx = dot(x, x);
        for (int r = 0; r < 3; ++r)
            for (int s = 0; s < 3; ++s)
                c->inertia[i][3 * r + s] =
                    inertia_com[9 * i + 3 * r + s] + m * ((r == s ? xx : 0.0) - x[r] * x[s]);
    }
    /* crba_local's constants: the composite masses summed in its order (children before parents), and the
       products with the fixed joint translations it moves them by */
    memcpy(c->composite_mass, c->mass, sizeof c->mass);
    for (int i = n - 1; i >= 0; --i) {
        double m = c->composite_mass[i];
        const double *pp = c->joint[i].p;
        double P[9] = {0, -pp[2], pp[1], pp[2], 0, -pp[0], -pp[1], pp[0], 0}, PP[9];
        mm(P, P, PP);
        for (int k = 0; k < 3; ++k) c->composite_mp[i][k] = m * pp[k];
        for (int k = 0; k < 9; ++k) c->composite_mPP[i][k] = m * PP[k];
        if (c->parent[i] >= 0) c->composite_mass[c->parent[i]] += m;
    }
    return c;
}

void chain_free(chain_t *c) { free(c); }

int chain_dof(const chain_t *c) { return c->n; }


static inline __attribute__((always_inline)) void kinematics_n(const chain_t *c, int n, const double *q,
                                                               kinematics_t *k) {
    for (int i = 0; i < n; ++i) {
        joint_placement(c, i, q[i], &k->local[i]);
        int p = c->parent[i];
        if (p < 0) {
            k->base[i] = k->local[i];
        } else { /* oMi = oMp * pMi */
            const placement_t *P = &k->base[p], *L = &k->local[i];
            mm(P->R, L->R, k->base[i].R);
            mv(P->R, L->p, k->base[i].p);
            for (int j = 0; j < 3; ++j) k->base[i].p[j] += P->p[j];
        }
    }
}

void chain_kinematics(const chain_t *c, const double *q, kinematics_t *k) {
    if (c->n == 6) /* the UR3: constant loop bounds, the same operations */
        kinematics_n(c, 6, q, k);
    else
        kinematics_n(c, c->n, q, k);
}

/* RNEA on given local placements: tau = M(q) qdd + C(q, qd) qd + g(q) - sum_i J_i^T fext_i, with gravity g
 * (base axes) and fext (n x 6, each joint's external force in its frame, or NULL). Featherstone, Rigid Body
 * Dynamics Algorithms (2008), table 5.1. */
/* RNEA's backward pass: each body's spatial force f_i projected on its joint axis (tau_i = S_i^T f_i) and
 * carried to its parent (f_p += X_i^* f_i); f is consumed. */
static inline __attribute__((always_inline)) void backward_pass(const chain_t *c, int n, const placement_t *local, double f[][6],
                                                       double *tau) {
    for (int i = n - 1; i >= 0; --i) {
        tau[i] = dot(c->axis[i], f[i] + 3);
        int p = c->parent[i];
        if (p >= 0) {
            double fp[6];
            force_to_parent(&local[i], f[i], fp);
            for (int k = 0; k < 6; ++k) f[p][k] += fp[k];
        }
    }
}

/* n: the chain's (a constant where the caller specialises it); fext_row: the one joint whose fext row is
 * given (the others are zero: subtracting +0 leaves every value as it is), or -1: all n rows; given_v: the
 * joints' velocities at these placements and qd (`velocities`, the same operations), or NULL. */
static inline __attribute__((always_inline)) void rnea_n(const chain_t *c, int n, const placement_t *local, const double *qd,
                                               const double *qdd, const double gravity[3], const double *fext,
                                               int fext_row, const double (*given_v)[6],
                                               double *tau) {
    double own_v[MAX_DOF][6], a[MAX_DOF][6], f[MAX_DOF][6];
    const double(*v)[6] = given_v != NULL ? given_v : (const double(*)[6])own_v;
    for (int i = 0; i < n; ++i) {
        int p = c->parent[i];
        const double *ax = c->axis[i];
        double ap[6] = {0};
        if (p < 0) {
            ap[0] = -gravity[0], ap[1] = -gravity[1], ap[2] = -gravity[2]; /* the base accelerates at -g */
        } else {
            memcpy(ap, a[p], sizeof ap);
        }
        motion_to_child(&local[i], ap, a[i]);
        double wq = qd[i], aq = qdd ? qdd[i] : 0.0;
        double s_qd[3] = {ax[0] * wq, ax[1] * wq, ax[2] * wq};
        /* v_i = X v_p + S qd; a_i = X a_p + S qdd + v_i x S qd (spatial cross: [v x w_s; w x w_s]) */
        if (given_v == NULL) {
            double vp[6] = {0};
            if (p >= 0) memcpy(vp, own_v[p], sizeof vp);
            motion_to_child(&local[i], vp, own_v[i]);
            for (int k = 0; k < 3; ++k) own_v[i][3 + k] += s_qd[k];
        }
        double t1[3], t2[3];
        cross(v[i], s_qd, t1);
        cross(v[i] + 3, s_qd, t2);
        for (int k = 0; k < 3; ++k) {
            a[i][k] += t1[k];
            a[i][3 + k] += ax[k] * aq + t2[k];
        }
        /* f_i = I a_i + v_i x* (I v_i) - fext_i, with v x* f = [w x f; w x n + v x f] */
        double Iv[6], Ia[6], c1[3], c2[3], c3[3];
        inertia_times(c->mass[i], c->h[i], c->inertia[i], v[i], Iv);
        inertia_times(c->mass[i], c->h[i], c->inertia[i], a[i], Ia);
        cross(v[i] + 3, Iv, c1);
        cross(v[i] + 3, Iv + 3, c2);
        cross(v[i], Iv, c3);
        for (int k = 0; k < 3; ++k) {
            f[i][k] = Ia[k] + c1[k];
            f[i][3 + k] = Ia[3 + k] + c2[k] + c3[k];
        }
        if (fext && (fext_row < 0 || fext_row == i))
            for (int k = 0; k < 6; ++k) f[i][k] -= fext[6 * i + k];
    }
    backward_pass(c, n, local, f, tau);
}

static void rnea_local(const chain_t *c, const placement_t *local, const double *qd, const double *qdd,
                       const double gravity[3], const double *fext, double *tau) {
    rnea_n(c, c->n, local, qd, qdd, gravity, fext, -1, NULL, tau);
}

/* RNEA at rest: the generalised gravity g(q) (a_i = X_i a_parent from the base's -g, f_i = I_i a_i). */
static inline __attribute__((always_inline)) void gravity_n(const chain_t *c, int n, const placement_t *local,
                                                            const double gravity[3], double *tau) {
    double a[MAX_DOF][6], f[MAX_DOF][6];
    for (int i = 0; i < n; ++i) {
        double ap[6] = {0};
        if (c->parent[i] < 0) {
            ap[0] = -gravity[0], ap[1] = -gravity[1], ap[2] = -gravity[2];
        } else {
            memcpy(ap, a[c->parent[i]], sizeof ap);
        }
        motion_to_child(&local[i], ap, a[i]);
        inertia_times(c->mass[i], c->h[i], c->inertia[i], a[i], f[i]);
    }
    backward_pass(c, n, local, f, tau);
}

static void gravity_local(const chain_t *c, const placement_t *local, const double gravity[3], double *tau) {
    gravity_n(c, c->n, local, gravity, tau);
}

/* CRBA on given local placements (chain_kinematics': each translation the joint's fixed one): the
 * joint-space inertia M(q), n x n row-major, full. Featherstone (2008), table 6.2, with the composite inertias
 * as (m, h, I about the origin); their masses and the terms of the fixed translations are the chain's
 * constants (chain_new). */
static inline __attribute__((always_inline)) void crba_n(const chain_t *c, int n, const placement_t *local, double *M) {
    const double *m = c->composite_mass;
    double h[MAX_DOF][3], I[MAX_DOF][9];
    memcpy(h, c->h, (size_t)n * sizeof h[0]);
    memcpy(I, c->inertia, (size_t)n * sizeof I[0]);
    memset(M, 0, (size_t)n * (size_t)n * sizeof *M); /* joints on different branches: 0 (a tree) */
    for (int i = n - 1; i >= 0; --i) {
        /* F = I_c S: the composite inertia's force for a unit rate of joint i */
        double S[6] = {0, 0, 0, c->axis[i][0], c->axis[i][1], c->axis[i][2]}, F[6];
        inertia_times(m[i], h[i], I[i], S, F);
        M[i * n + i] = dot(c->axis[i], F + 3);
        int j = i;
        while (c->parent[j] >= 0) {
            double Fp[6];
            force_to_parent(&local[j], F, Fp);
            memcpy(F, Fp, sizeof F);
            j = c->parent[j];
            M[i * n + j] = M[j * n + i] = dot(c->axis[j], F + 3);
        }
        int p = c->parent[i];
        if (p >= 0) { /* the composite inertia moved into the parent frame:
                         h_p = R h + m p, I_p = R I R^T - [p]x[Rh]x - [Rh]x[p]x - m [p]x[p]x */
            const placement_t *X = &local[i];
            double Rh[3], RI[9], RIRt[9];
            mv(X->R, h[i], Rh);
            mm(X->R, I[i], RI);
            mmt(RI, X->R, RIRt);
            const double *pp = X->p;
            double P[9] = {0, -pp[2], pp[1], pp[2], 0, -pp[0], -pp[1], pp[0], 0};
            double H[9] = {0, -Rh[2], Rh[1], Rh[2], 0, -Rh[0], -Rh[1], Rh[0], 0};
            double PH[9], HP[9];
            mm(P, H, PH);
            mm(H, P, HP);
            for (int k = 0; k < 3; ++k) h[p][k] += Rh[k] + c->composite_mp[i][k];
            for (int k = 0; k < 9; ++k) I[p][k] += RIRt[k] - PH[k] - HP[k] - c->composite_mPP[i][k];
        }
    }
}

void crba_local(const chain_t *c, const placement_t *local, double *M) { crba_n(c, c->n, local, M); }

/* Factor M + diag(armature) = L L^T in place (M symmetric positive definite, n x n row-major; L in its lower
 * triangle, the strict upper triangle untouched); -1 if it is not positive definite. */
static inline __attribute__((always_inline)) int cholesky_factor_n(int n, double *M, const double *armature) {
    for (int i = 0; i < n; ++i) M[i * n + i] += armature ? armature[i] : 0.0;
    for (int j = 0; j < n; ++j) {
        double d = M[j * n + j];
        for (int k = 0; k < j; ++k) d -= M[j * n + k] * M[j * n + k];
        if (!(d > 0.0)) return -1;
        d = sqrt(d);
        M[j * n + j] = d;
        for (int i = j + 1; i < n; ++i) {
            double s = M[i * n + j];
            for (int k = 0; k < j; ++k) s -= M[i * n + k] * M[j * n + k];
            M[i * n + j] = s / d;
        }
    }
    return 0;
}

int cholesky_factor(int n, double *M, const double *armature) { return cholesky_factor_n(n, M, armature); }

/* One column of cholesky_substitute. */
static inline __attribute__((always_inline)) void cholesky_substitute1(int n, const double *L, double *b) {
    for (int i = 0; i < n; ++i) {
        double s = b[i];
        for (int k = 0; k < i; ++k) s -= L[i * n + k] * b[k];
        b[i] = s / L[i * n + i];
    }
    for (int i = n - 1; i >= 0; --i) {
        double s = b[i];
        for (int k = i + 1; k < n; ++k) s -= L[k * n + i] * b[k];
        b[i] = s / L[i * n + i];
    }
}

/* Solve L L^T x = b in place with a factor of cholesky_factor; b has m columns (n x m row-major), each solved
 * with the same operations in the same order as a single one (one column: cholesky_substitute1). */
void cholesky_substitute(int n, const double *L, double *b, int m) {
    for (int i = 0; i < n; ++i) { /* L y = b */
        double *bi = b + i * m;
        for (int k = 0; k < i; ++k)
            for (int c = 0; c < m; ++c) bi[c] -= L[i * n + k] * b[k * m + c];
        for (int c = 0; c < m; ++c) bi[c] = bi[c] / L[i * n + i];
    }
    for (int i = n - 1; i >= 0; --i) { /* L^T x = y */
        double *bi = b + i * m;
        for (int k = i + 1; k < n; ++k)
            for (int c = 0; c < m; ++c) bi[c] -= L[k * n + i] * b[k * m + c];
        for (int c = 0; c < m; ++c) bi[c] = bi[c] / L[i * n + i];
    }
}

/* Forward dynamics on given local placements: qdd = (M + diag(armature))^-1 (tau - b(q, qd, fext)), with
 * M + diag(armature) = L L^T (Cholesky); -1 if it is not positive definite. n and fext_row as rnea_n's. */
static inline __attribute__((always_inline)) int forward_dynamics_n(const chain_t *c, int n, const placement_t *local,
                                                          const double *qd, const double *tau,
                                                          const double gravity[3], const double *fext,
                                                          int fext_row, const double (*given_v)[6],
                                                          const double *armature, double *qdd) {
    double M[MAX_DOF * MAX_DOF], bias[MAX_DOF];
    rnea_n(c, n, local, qd, NULL, gravity, fext, fext_row, given_v, bias);
    crba_n(c, n, local, M);
    for (int i = 0; i < n; ++i) qdd[i] = tau[i] - bias[i];
    if (cholesky_factor_n(n, M, armature) != 0) return -1;
    cholesky_substitute1(n, M, qdd);
    return 0;
}

static int forward_dynamics_local(const chain_t *c, const placement_t *local, const double *qd,
                                  const double *tau, const double gravity[3], const double *fext,
                                  int fext_row, const double (*given_v)[6], const double *armature,
                                  double *qdd) {
    /* six joints (the UR3): the loops' bounds constants, the velocities given or not, the same operations */
    if (c->n == 6 && given_v != NULL)
        return forward_dynamics_n(c, 6, local, qd, tau, gravity, fext, fext_row, given_v, armature, qdd);
    if (c->n == 6)
        return forward_dynamics_n(c, 6, local, qd, tau, gravity, fext, fext_row, NULL, armature, qdd);
    return forward_dynamics_n(c, c->n, local, qd, tau, gravity, fext, fext_row, given_v, armature, qdd);
}

/* The public entry points (ctypes): arrays of the chain's n joints; fext n x 6 or NULL. */

void chain_rnea(const chain_t *c, const double *q, const double *qd, const double *qdd, const double *gravity,
                const double *fext, double *tau) {
    kinematics_t k;
    chain_kinematics(c, q, &k);
    rnea_local(c, k.local, qd, qdd, gravity, fext, tau);
}

void chain_crba(const chain_t *c, const double *q, double *M) {
    kinematics_t k;
    chain_kinematics(c, q, &k);
    crba_local(c, k.local, M);
}

int chain_forward_dynamics(const chain_t *c, const double *q, const double *qd, const double *tau,
                           const double *gravity, const double *fext, const double *armature, double *qdd) {
    kinematics_t k;
    chain_kinematics(c, q, &k);
    return forward_dynamics_local(c, k.local, qd, tau, gravity, fext, -1, NULL, armature, qdd);
}

/* The joints' velocities (n x 6, local frames) for rates qd: v_i = X_i v_parent + S_i qd_i. */
static void velocities(const chain_t *c, const placement_t *local, const double *qd, double (*v)[6]) {
    for (int i = 0; i < c->n; ++i) {
        double vp[6] = {0};
        if (c->parent[i] >= 0) memcpy(vp, v[c->parent[i]], sizeof vp);
        motion_to_child(&local[i], vp, v[i]);
        for (int k = 0; k < 3; ++k) v[i][3 + k] += c->axis[i][k] * qd[i];
    }
}

/* A frame fixed to joint j at placement F: its pose in the base and its velocity [v; w] in base axes at its
 * origin (Pinocchio's LOCAL_WORLD_ALIGNED). out: p (3), R (9, row-major), v (3), w (3). */
static void frame_motion(const kinematics_t *k, const double (*v)[6], int j, const placement_t *F,
                         double out[18]) {
    double t[3], lin[3];
    const placement_t *B = &k->base[j];
    mv(B->R, F->p, t);
    for (int i = 0; i < 3; ++i) out[i] = B->p[i] + t[i];
    mm(B->R, F->R, out + 3);
    cross(v[j] + 3, F->p, t); /* the joint's velocity moved to the frame origin, joint axes */
    for (int i = 0; i < 3; ++i) lin[i] = v[j][i] + t[i];
    mv(B->R, lin, out + 12);
    mv(B->R, v[j] + 3, out + 15);
}

void chain_frame_motion(const chain_t *c, const double *q, const double *qd, int joint, const double *frame_R,
                        const double *frame_p, double *out) {
    placement_t F;
    memcpy(F.R, frame_R, sizeof F.R);
    memcpy(F.p, frame_p, sizeof F.p);
    kinematics_t k;
    chain_kinematics(c, q, &k);
    double v[MAX_DOF][6];
    velocities(c, k.local, qd, v);
    frame_motion(&k, (const double(*)[6])v, joint, &F, out);
}

/* --- servoJ's reference (rig.arm.sim.ServoJTracker) ----------------------------------------------------- */

/* The tracker's state, n joints: q_r, qd_r, start, goal (n each), then elapsed, stopping (0/1), deceleration.
 * servo: interpolation time, gain, lookahead. One semi-implicit Euler step of h seconds of
 * qdd_r = gain (q_i - (q_r + lookahead qd_r)), q_i interpolated from start to goal, qd_r clamped to qd_max;
 * when stopping, qd_r decelerates to rest and the interpolation holds where the reference is. */
void servoj_update(int n, const double *servo, const double *qd_max, double *state, double h) {
    double *q_r = state, *qd_r = state + n, *start = state + 2 * n, *goal = state + 3 * n;
    double *misc = state + 4 * n; /* elapsed, stopping, deceleration */
    if (misc[1] != 0.0) {
        double dv = misc[2] * h;
        for (int i = 0; i < n; ++i) {
            double speed = fabs(qd_r[i]) - dv;
            qd_r[i] = speed > 0.0 ? copysign(speed, qd_r[i]) : 0.0;
            q_r[i] = q_r[i] + h * qd_r[i];
            start[i] = goal[i] = q_r[i]; /* a later command starts from where it stopped */
        }
        misc[0] = servo[0];
        return;
    }
    misc[0] += h;
    double time = servo[0], gain = servo[1], lookahead = servo[2];
    double s = misc[0] / time;
    if (s > 1.0) s = 1.0;
    for (int i = 0; i < n; ++i) {
        double q_i = start[i] + s * (goal[i] - start[i]);
        double v = qd_r[i] + h * (gain * (q_i - (q_r[i] + lookahead * qd_r[i])));
        if (!(v >= -qd_max[i] && v <= qd_max[i])) v = v > 0.0 ? qd_max[i] : -qd_max[i];
        qd_r[i] = v;
        q_r[i] = q_r[i] + h * v;
    }
}

/* A new set point q for servoJ (rig.arm.sim.ServoJTracker.command): the interpolation restarts from the
 * interpolated target now (start + min(elapsed / time, 1) (goal - start)) towards q, not stopping. With
 * limits (q_min, q_max, qd_limit: n each; NULL: no check), SimulatedArm.servo's checks first: 1 if q is not
 * finite, 2 if qd is not, 3 if q is outside [q_min, q_max], 4 if |qd| > qd_limit (then nothing changes);
 * else 0. */
int servoj_command(int n, const double *servo, double *state, const double *q, const double *qd,
                   const double *q_min, const double *q_max, const double *qd_limit) {
    if (q_min != NULL) {
        for (int i = 0; i < n; ++i)
            if (!isfinite(q[i])) return 1;
        for (int i = 0; i < n; ++i)
            if (!isfinite(qd[i])) return 2;
        for (int i = 0; i < n; ++i)
            if (q[i] < q_min[i] || q[i] > q_max[i]) return 3;
        for (int i = 0; i < n; ++i)
            if (fabs(qd[i]) > qd_limit[i]) return 4;
    }
    double *start = state + 2 * n, *goal = state + 3 * n, *misc = state + 4 * n;
    double s = misc[0] / servo[0];
    if (s > 1.0) s = 1.0;
    for (int i = 0; i < n; ++i) {
        start[i] = start[i] + s * (goal[i] - start[i]);
        goal[i] = q[i];
    }
    misc[0] = misc[1] = 0.0; /* elapsed, not stopping */
    return 0;
}

/* --- the simulated arm (rig.arm.sim.SimulatedArm.step) -------------------------------------------------- */

enum { LOOP_ENABLED = 1, LOOP_INTEGRAL = 2, LOOP_FEEDFORWARD = 4 };

struct arm {
    const chain_t *plant, *controller; /* kept alive by the Python owner */
    int n, flags, tcp_joint;
    placement_t tcp; /* tcp joint frame -> tcp */
    double kp[MAX_DOF], kd[MAX_DOF], ki[MAX_DOF], tau_max[MAX_DOF], integral_bound[MAX_DOF];
    double q_min[MAX_DOF], q_max[MAX_DOF], qd_max[MAX_DOF];
    double servo[3];                 /* servoJ time, gain, lookahead */
    double controller_gravity[3];    /* the controller model's gravity (installation, base at rest) */
    int shared_geometry; /* the controller's chain has the plant's joints: its placements are the plant's */
    /* the state, Python-owned arrays bound by arm_bind */
    double *q, *qd, *qdd, *tau, *integral, *tracker, *gravity;
    /* the plant's kinematics at kinematics_q (the tcp's motion and the step at the same q share them) */
    kinematics_t kinematics;
    double kinematics_q[MAX_DOF];
    int kinematics_valid;
    /* the joints' velocities at those kinematics and velocities_qd (the tcp's motion computes them, the
       step's RNEA at the same state reads them) */
    double velocities[MAX_DOF][6];
    double velocities_qd[MAX_DOF];
    int velocities_valid;
};

/* The plant's kinematics at the arm's q, computed once per configuration. */
static const kinematics_t *arm_kinematics(arm_t *a) {
    size_t size = (size_t)a->n * sizeof(double);
    if (!a->kinematics_valid || memcmp(a->kinematics_q, a->q, size) != 0) {
        chain_kinematics(a->plant, a->q, &a->kinematics);
        memcpy(a->kinematics_q, a->q, size);
        a->kinematics_valid = 1;
        a->velocities_valid = 0;
    }
    return &a->kinematics;
}

/* The plant's joint velocities at the arm's q and qd if arm_velocities computed them since (bitwise the same
 * state: a -0 is not a +0), else NULL. Call after arm_kinematics. */
static const double (*arm_known_velocities(const arm_t *a))[6] {
    size_t size = (size_t)a->n * sizeof(double);
    if (a->velocities_valid && memcmp(a->velocities_qd, a->qd, size) == 0)
        return (const double(*)[6])a->velocities;
    return NULL;
}

/* The plant's joint velocities at the arm's q and qd, computed once per state. */
static const double (*arm_velocities(arm_t *a))[6] {
    const kinematics_t *k = arm_kinematics(a);
    const double(*v)[6] = arm_known_velocities(a);
    if (v != NULL) return v;
    velocities(a->plant, k->local, a->qd, a->velocities);
    memcpy(a->velocities_qd, a->qd, (size_t)a->n * sizeof(double));
    a->velocities_valid = 1;
    return (const double(*)[6])a->velocities;
}

/* gains: kp, kd, ki (n each); limits: tau_max, integral_bound, q_min, q_max, qd_max (n each); servo: time,
 * gain, lookahead; tcp: joint index, then R (9), p (3) of the tcp in that joint's frame. */
arm_t *arm_new(const chain_t *plant, const chain_t *controller, int flags, const double *gains,
               const double *limits, const double *servo, const double *controller_gravity, int tcp_joint,
               const double *tcp) {
    int n = plant->n;
    if (controller->n != n || tcp_joint < 0 || tcp_joint >= n) return NULL;
    arm_t *a = calloc(1, sizeof *a);
    if (a == NULL) return NULL;
    a->plant = plant;
    a->controller = controller;
    a->n = n;
    a->flags = flags;
    a->tcp_joint = tcp_joint;
    memcpy(a->tcp.R, tcp, 9 * sizeof(double));
    memcpy(a->tcp.p, tcp + 9, 3 * sizeof(double));
    size_t sz = (size_t)n * sizeof(double);
    memcpy(a->kp, gains, sz);
    memcpy(a->kd, gains + n, sz);
    memcpy(a->ki, gains + 2 * n, sz);
    memcpy(a->tau_max, limits, sz);
    memcpy(a->integral_bound, limits + n, sz);
    memcpy(a->q_min, limits + 2 * n, sz);
    memcpy(a->q_max, limits + 3 * n, sz);
    memcpy(a->qd_max, limits + 4 * n, sz);
    memcpy(a->servo, servo, 3 * sizeof(double));
    memcpy(a->controller_gravity, controller_gravity, 3 * sizeof(double));
    a->shared_geometry = memcmp(plant->parent, controller->parent, sizeof plant->parent) == 0 &&
                         memcmp(plant->joint, controller->joint, sizeof plant->joint) == 0 &&
                         memcmp(plant->axis, controller->axis, sizeof plant->axis) == 0;
    return a;
}

void arm_free(arm_t *a) { free(a); }

/* The state arrays the arm reads and writes (n each; tracker: servoj_update's layout; gravity: 3, the
 * plant's effective gravity in base axes). */
void arm_bind(arm_t *a, double *q, double *qd, double *qdd, double *tau, double *integral, double *tracker,
              double *gravity) {
    a->q = q, a->qd = qd, a->qdd = qdd, a->tau = tau, a->integral = integral, a->tracker = tracker;
    a->gravity = gravity;
}

/* One step of h seconds under the environment's wrench on the tcp ([f; tau], base axes; NULL: none):
 * the servoJ reference, the joint loop (PID on the reference + the controller's gravity model, clipped, the
 * integral clamped), the plant's forward dynamics with the servo's damping taken implicitly (an armature
 * h Kd on the joints whose torque did not saturate), semi-implicit Euler, hard stops at the position
 * limits. A mass matrix that is not positive definite (a non-finite state) gives qdd = NaN, and so a NaN
 * state, as a diverged simulation does (the world reports it). */
void arm_step(arm_t *a, double h, const double *wrench) {
    int n = a->n;
    double *q = a->q, *qd = a->qd;
    servoj_update(n, a->servo, a->qd_max, a->tracker, h);
    const double *q_r = a->tracker, *qd_r = a->tracker + n;
    int enabled = a->flags & LOOP_ENABLED;
    if (enabled && (a->flags & LOOP_INTEGRAL)) {
        for (int i = 0; i < n; ++i) {
            double e = a->integral[i] + h * (q_r[i] - q[i]), b = a->integral_bound[i];
            if (!(e >= -b && e <= b)) e = e > 0.0 ? b : -b;
            a->integral[i] = e;
        }
    }
    const kinematics_t *k = arm_kinematics(a);
    double tau[MAX_DOF] = {0}, armature[MAX_DOF] = {0};
    if (enabled) {
        double g[MAX_DOF];
        if (a->flags & LOOP_FEEDFORWARD) { /* the controller's gravity model at q */
            if (a->shared_geometry) {
                gravity_local(a->controller, k->local, a->controller_gravity, g);
            } else {
                kinematics_t kc;
                chain_kinematics(a->controller, q, &kc);
                gravity_local(a->controller, kc.local, a->controller_gravity, g);
            }
        }
        for (int i = 0; i < n; ++i) {
            double t = a->kp[i] * (q_r[i] - q[i]) + a->kd[i] * (qd_r[i] - qd[i]);
            if (a->flags & LOOP_INTEGRAL) t = t + a->ki[i] * a->integral[i];
            if (a->flags & LOOP_FEEDFORWARD) t = t + g[i];
            double m = a->tau_max[i];
            if (!(t >= -m && t <= m)) t = t > 0.0 ? m : -m;
            tau[i] = t;
            /* the servo's damping is stiff against the wrist's small inertias: implicit,
               -Kd qd_next = -Kd (qd + h qdd), an armature h Kd (MuJoCo's implicit damping); a joint whose
               torque saturated keeps it explicit */
            armature[i] = fabs(t) >= m ? 0.0 : h * a->kd[i];
        }
    }
    double fext[MAX_DOF * 6], *fx = NULL; /* only the tcp joint's row is read */
    if (wrench) { /* [f; tau] at the tcp, base axes -> the tcp joint's axes, the moment moved to its origin */
        int j = a->tcp_joint;
        const placement_t *B = &k->base[j];
        double *fj = fext + 6 * j, t[3];
        mtv(B->R, wrench, fj);
        mtv(B->R, wrench + 3, fj + 3);
        cross(a->tcp.p, fj, t);
        for (int i = 0; i < 3; ++i) fj[3 + i] += t[i];
        fx = fext;
    }
    double qdd[MAX_DOF];
    if (forward_dynamics_local(a->plant, k->local, qd, tau, a->gravity, fx, a->tcp_joint,
                               arm_known_velocities(a), armature, qdd) != 0)
        for (int i = 0; i < n; ++i) qdd[i] = NAN;
    for (int i = 0; i < n; ++i) {
        a->tau[i] = tau[i] - armature[i] * qdd[i]; /* what the servo applied */
        a->qdd[i] = qdd[i];
        qd[i] = qd[i] + h * qdd[i];
        q[i] = q[i] + h * qd[i];
        if (q[i] < a->q_min[i] || q[i] > a->q_max[i]) { /* a hard stop */
            q[i] = q[i] < a->q_min[i] ? a->q_min[i] : a->q_max[i];
            qd[i] = 0.0;
        }
    }
}

/* The pose in the base of a frame fixed to joint j at placement (R (9), p (3)) at the arm's q: p (3), R (9). */
void arm_frame(arm_t *a, int j, const double *placement, double *out) {
    const placement_t *B = &arm_kinematics(a)->base[j];
    double t[3];
    mv(B->R, placement + 9, t);
    for (int i = 0; i < 3; ++i) out[i] = B->p[i] + t[i];
    mm(B->R, placement, out + 3);
}

/* 1 while the joint state is finite (a diverged simulation is not). */
int arm_finite(const arm_t *a) {
    double sum = 0.0;
    for (int i = 0; i < a->n; ++i) sum += a->q[i] + a->qd[i];
    return isfinite(sum);
}

/* The tcp's pose in the base and its velocity at the current state (chain_frame_motion's layout). */
void arm_tcp_motion(arm_t *a, double *out) {
    const double(*v)[6] = arm_velocities(a);
    frame_motion(&a->kinematics, v, a->tcp_joint, &a->tcp, out);
}
