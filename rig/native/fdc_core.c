/* The forward dynamics controller's cycle (hil.control.fdc.ForwardDynamicsController; paper eq. (5)-(6)) in C:
 * one call per 125 Hz control cycle computes the model terms of the nominal arm at the measured q (the
 * controlled frame's pose and LOCAL_WORLD_ALIGNED Jacobian, the SO(3) log map's Jacobian, the joint inertia
 * with the implicit damping's armature, Pinocchio's Coriolis matrix), the injected damping of eq. (6), the
 * cycle's linear map of FZI's Euler steps and its power, and the command's position and speed limits.
 *
 * The nominal arm is a chain_t (arm_core.c) read from the FDC's Pinocchio model; the controller's choices
 * (the frozen coefficients, the linearised pose error, the implicit damping, the limits) are documented in
 * hil/control/fdc.py, whose ForwardDynamicsController owns the state arrays this code reads and writes.
 * Conventions are Pinocchio's: spatial vectors [linear; angular], matrices row-major.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "core.h"

/* params' layout (hil.control.fdc.FdcParams, in this order) */
enum {
    P_KP, P_KO, P_DP, P_DO, P_B_MAX, P_A, P_ITERATIONS, P_INTERNAL_DT, P_VELOCITY_DAMPING, P_MAX_POSITION,
    P_MAX_ANGLE, P_NEGLIGIBLE_DAMPING, P_BOUND_FROM_SET_POINT, FDC_PARAMS
};
/* status' layout: b of eq. (6), saturated (0/1), sigma_min (NaN when the Cholesky test made it unneeded) */
enum { S_DAMPING, S_SATURATED, S_SIGMA_MIN, FDC_STATUS };

typedef struct fdc {
    const chain_t *chain; /* kept alive by the Python owner */
    int n, frame_joint, iterations, bound_from_set_point;
    int on_path[MAX_DOF];          /* 1: joint i moves the controlled frame (it or an ancestor of its joint) */
    int deeper[MAX_DOF][MAX_DOF];  /* the deeper of joints i, j when one supports the other, else -1 */
    placement_t frame;             /* the controlled frame in its joint's frame */
    double K[6], D[6];
    double h, c, b_max, a, sigma_negligible_sq, max_position, max_angle;
    double q_min[MAX_DOF], q_max[MAX_DOF], qd_limit[MAX_DOF];
    /* the Python-owned arrays bound by fdc_bind */
    const double *q, *target;              /* q (n); the target pose p (3), R (9) */
    double *qd_sim, *q_cmd, *qd_cmd;       /* n each */
    double *status, *pose;                 /* FDC_STATUS; the frame's pose p (3), R (9) */
    /* the kinematics at kinematics_q (fdc_frame_pose and the cycle at the same q share them) */
    int kinematics_valid;
    double kinematics_q[MAX_DOF];
    kinematics_t k;
    double J[6 * MAX_DOF]; /* 6 x n, LOCAL_WORLD_ALIGNED at the frame's origin */
    double p[3], R[9];     /* the frame's pose in the base */
} fdc_t;

/* --- SO(3) and linear algebra ---------------------------------------------------------------------------- */

/* The Jacobian of the SO(3) log map at log = theta u (Pinocchio's Jlog3, with its Taylor branch below
 * eps^(1/4)): d log(R exp(dw)) / d dw = alpha log log^T + diag I + [log]x / 2, with
 * sin / (1 - cos) = cot(theta / 2) from the half angle (Pinocchio's sin(theta) / (1 - cos(theta)) carries a
 * round-off of eps / (1 - cos theta), 1e-8 just above the branch). */
static void jlog3(double theta, const double w[3], double out[9]) {
    double alpha, diag;
    if (theta < 1.220703125e-4) { /* TaylorSeriesExpansion<double>::precision<3>() = eps^(1/4) */
        alpha = 1.0 / 12.0 + theta * theta / 720.0;
        diag = 0.5 * (2.0 - theta * theta / 6.0);
    } else {
        double st_1mct = cos(0.5 * theta) / sin(0.5 * theta);
        alpha = 1.0 / (theta * theta) - st_1mct / (2.0 * theta);
        diag = 0.5 * (theta * st_1mct);
    }
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) out[3 * i + j] = alpha * w[i] * w[j] + (i == j ? diag : 0.0);
    out[1] -= 0.5 * w[2], out[2] += 0.5 * w[1];
    out[3] += 0.5 * w[2], out[5] -= 0.5 * w[0];
    out[6] -= 0.5 * w[1], out[7] += 0.5 * w[0];
}

void fdc_jlog3(const double R[9], double out[9]) {
    double w[3];
    so3_log(R, w);
    jlog3(sqrt(dot(w, w)), w, out);
}

/* sigma_min of a rows x cols row-major matrix (rows, cols <= MAX_DOF): one-sided Jacobi (Hestenes) on the
 * columns of the matrix or of its transpose, whichever has fewer, so that the min(rows, cols) singular
 * values are the column norms at convergence (accurate to round-off relative to each, small ones too). */
double fdc_sigma_min(int rows, int cols, const double *A) {
    int transpose = cols > rows, m = transpose ? cols : rows, p = transpose ? rows : cols;
    double U[MAX_DOF][MAX_DOF]; /* U[j]: column j, m entries */
    for (int j = 0; j < p; ++j)
        for (int i = 0; i < m; ++i) U[j][i] = transpose ? A[j * cols + i] : A[i * cols + j];
    for (int sweep = 0; sweep < 60; ++sweep) {
        int rotated = 0;
        for (int i = 0; i < p - 1; ++i)
            for (int j = i + 1; j < p; ++j) {
                double alpha = 0.0, beta = 0.0, gamma = 0.0;
                for (int r = 0; r < m; ++r) {
                    alpha += U[i][r] * U[i][r];
                    beta += U[j][r] * U[j][r];
                    gamma += U[i][r] * U[j][r];
                }
                if (!(fabs(gamma) > 1e-15 * sqrt(alpha * beta))) continue; /* orthogonal to round-off */
                rotated = 1;
                double zeta = (beta - alpha) / (2.0 * gamma);
                double t = (zeta >= 0.0 ? 1.0 : -1.0) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                double cs = 1.0 / sqrt(1.0 + t * t), sn = cs * t;
                for (int r = 0; r < m; ++r) {
                    double x = U[i][r], y = U[j][r];
                    U[i][r] = cs * x - sn * y;
                    U[j][r] = sn * x + cs * y;
                }
            }
        if (!rotated) break;
    }
    double smallest = INFINITY;
    for (int j = 0; j < p; ++j) {
        double s = 0.0;
        for (int r = 0; r < m; ++r) s += U[j][r] * U[j][r];
        if (s < smallest) smallest = s;
    }
    return sqrt(smallest);
}

/* Paper eq. (6): the injected joint damping b = b_max exp(-sigma_min^2 / a^2), b_max at a singularity
 * (sigma_min = 0), vanishing a few widths a away from it. */
double fdc_singularity_damping(double sigma_min, double b_max, double a) {
    return b_max * exp(-(sigma_min * sigma_min) / (a * a));
}

/* The task-space pose error e = [p_t - p; log(R_t R^T)] (base axes), each part clamped in norm. */
void fdc_pose_error(const double p[3], const double R[9], const double p_t[3], const double R_t[9],
                    double max_position, double max_angle, double e[6]) {
    double E[9];
    mmt(R_t, R, E);
    for (int i = 0; i < 3; ++i) e[i] = p_t[i] - p[i];
    so3_log(E, e + 3);
    double limits[2] = {max_position, max_angle};
    for (int part = 0; part < 2; ++part) {
        double *x = e + 3 * part, norm = sqrt(dot(x, x));
        if (norm > limits[part]) {
            double s = limits[part] / norm;
            x[0] = s * x[0], x[1] = s * x[1], x[2] = s * x[2];
        }
    }
}

/* --- the nominal arm's terms ----------------------------------------------------------------------------- */

/* params: FDC_PARAMS floats; limits: q_min, q_max, qd_limit (n each); frame: R (9), p (3) in the frame's
 * joint. NULL if the frame's joint is not one of the chain's. */
fdc_t *fdc_new(const chain_t *chain, int frame_joint, const double *frame, const double *params,
               const double *limits) {
    int n = chain->n;
    if (frame_joint < 0 || frame_joint >= n) return NULL;
    fdc_t *f = calloc(1, sizeof *f);
    if (f == NULL) return NULL;
    f->chain = chain;
    f->n = n;
    f->frame_joint = frame_joint;
    memcpy(f->frame.R, frame, 9 * sizeof(double));
    memcpy(f->frame.p, frame + 9, 3 * sizeof(double));
    for (int i = 0; i < 3; ++i) {
        f->K[i] = params[P_KP], f->K[3 + i] = params[P_KO];
        f->D[i] = params[P_DP], f->D[3 + i] = params[P_DO];
    }
    f->b_max = params[P_B_MAX], f->a = params[P_A];
    f->iterations = (int)params[P_ITERATIONS];
    f->h = params[P_INTERNAL_DT], f->c = params[P_VELOCITY_DAMPING];
    f->max_position = params[P_MAX_POSITION], f->max_angle = params[P_MAX_ANGLE];
    /* sigma_min above sqrt(this): b of eq. (6) below the negligible damping (hil/control/fdc.py's doc) */
    double ratio = params[P_B_MAX] / params[P_NEGLIGIBLE_DAMPING];
    f->sigma_negligible_sq = ratio > 1.0 ? f->a * f->a * log(ratio) : 0.0;
    f->bound_from_set_point = params[P_BOUND_FROM_SET_POINT] != 0.0;
    size_t sz = (size_t)n * sizeof(double);
    memcpy(f->q_min, limits, sz);
    memcpy(f->q_max, limits + n, sz);
    memcpy(f->qd_limit, limits + 2 * n, sz);
    int supports[MAX_DOF][MAX_DOF] = {{0}}; /* supports[i][j]: j is i or one of its ancestors */
    for (int i = 0; i < n; ++i)
        for (int j = i; j >= 0; j = chain->parent[j]) supports[i][j] = 1;
    for (int i = 0; i < n; ++i) {
        f->on_path[i] = supports[frame_joint][i];
        for (int j = 0; j < n; ++j) f->deeper[i][j] = supports[i][j] ? i : (supports[j][i] ? j : -1);
    }
    return f;
}

void fdc_free(fdc_t *f) { free(f); }

void fdc_bind(fdc_t *f, const double *q, const double *target, double *qd_sim, double *q_cmd, double *qd_cmd,
              double *status, double *pose) {
    f->q = q, f->target = target, f->qd_sim = qd_sim, f->q_cmd = q_cmd, f->qd_cmd = qd_cmd;
    f->status = status, f->pose = pose;
}

/* The kinematics, the frame's pose and its Jacobian at q, computed once per configuration. Column i of the
 * LOCAL_WORLD_ALIGNED Jacobian: [z_i x (p - p_i); z_i] for a joint moving the frame (z_i its axis in the
 * base, p_i its origin, p the frame's), 0 for the others. */
static void frame_kinematics(fdc_t *f, const double *q) {
    int n = f->n;
    size_t size = (size_t)n * sizeof(double);
    if (f->kinematics_valid && memcmp(f->kinematics_q, q, size) == 0) return;
    chain_kinematics(f->chain, q, &f->k);
    const placement_t *B = &f->k.base[f->frame_joint];
    double t[3];
    mv(B->R, f->frame.p, t);
    for (int i = 0; i < 3; ++i) f->p[i] = B->p[i] + t[i];
    mm(B->R, f->frame.R, f->R);
    for (int i = 0; i < n; ++i) {
        double z[3] = {0.0, 0.0, 0.0}, r[3], lin[3] = {0.0, 0.0, 0.0};
        if (f->on_path[i]) {
            const placement_t *Bi = &f->k.base[i];
            mv(Bi->R, f->chain->axis[i], z);
            for (int k = 0; k < 3; ++k) r[k] = f->p[k] - Bi->p[k];
            cross(z, r, lin);
        }
        for (int k = 0; k < 3; ++k) {
            f->J[k * n + i] = lin[k];
            f->J[(3 + k) * n + i] = z[k];
        }
    }
    memcpy(f->kinematics_q, q, size);
    f->kinematics_valid = 1;
}

/* [x]x, row-major. */
static void skew(const double x[3], double out[9]) {
    out[0] = 0.0, out[1] = -x[2], out[2] = x[1];
    out[3] = x[2], out[4] = 0.0, out[5] = -x[0];
    out[6] = -x[1], out[7] = x[0], out[8] = 0.0;
}

/* The motion cross product a x m for motions [v; w]: [w x m_v + v x m_w; w x m_w]. */
static void motion_cross(const double a[6], const double m[6], double out[6]) {
    double t1[3], t2[3], t3[3];
    cross(a + 3, m, t1);
    cross(a, m + 3, t2);
    cross(a + 3, m + 3, t3);
    for (int k = 0; k < 3; ++k) out[k] = t1[k] + t2[k], out[3 + k] = t3[k];
}

/* The Coriolis matrix C(q, qd) of the chain as Pinocchio's computeCoriolisMatrix defines it (C qd = the
 * Coriolis and centrifugal torques, dH/dt - 2 C skew-symmetric): with, in the base frame at its origin, each
 * joint's motion subspace S_j, its rate dS_j = V_j x S_j (V_j the velocity of body j), each body's spatial
 * inertia Y_b and B_b = (V_b x* Y_b - Y_b V_b x + (Y_b V_b) x^) / 2 (below), and their sums Yc_k, Bc_k over the
 * subtree of k, C_ij = S_i^T (Yc_k dS_j + Bc_k S_j), k the deeper of i and j (0 when neither supports the
 * other). The splitting of C qd into C is Pinocchio's (its CoriolisMatrixForwardStep / BackwardStep). */
static void coriolis_matrix(const fdc_t *f, const double *qd, double *C) {
    int n = f->n;
    const chain_t *ch = f->chain;
    double S[MAX_DOF][6], dS[MAX_DOF][6], V[MAX_DOF][6];
    double m[MAX_DOF], hw[MAX_DOF][3], Iw[MAX_DOF][9], pl[MAX_DOF][3], B22[MAX_DOF][9];
    for (int i = 0; i < n; ++i) {
        const placement_t *X = &f->k.base[i];
        double *z = S[i] + 3;
        mv(X->R, ch->axis[i], z);
        cross(X->p, z, S[i]);
        int parent = ch->parent[i];
        for (int k = 0; k < 6; ++k) V[i][k] = (parent >= 0 ? V[parent][k] : 0.0) + S[i][k] * qd[i];
        motion_cross(V[i], S[i], dS[i]);
        /* the body's inertia moved to the base frame's origin: h = R h + m p,
           I = R I R^T - [p]x[Rh]x - [Rh]x[p]x - m [p]x[p]x (arm_core.c's crba_local, the same move) */
        double Rh[3], RI[9], Rt[9];
        mv(X->R, ch->h[i], Rh);
        for (int r = 0; r < 3; ++r)
            for (int s = 0; s < 3; ++s) Rt[3 * r + s] = X->R[3 * s + r];
        mm(X->R, ch->inertia[i], RI);
        mm(RI, Rt, Iw[i]);
        const double *pp = X->p;
        double P[9], Hx[9], PH[9], HP[9], PP[9];
        skew(pp, P), skew(Rh, Hx);
        mm(P, Hx, PH);
        mm(Hx, P, HP);
        mm(P, P, PP);
        m[i] = ch->mass[i];
        for (int k = 0; k < 3; ++k) hw[i][k] = Rh[k] + m[i] * pp[k];
        for (int k = 0; k < 9; ++k) Iw[i][k] += -PH[k] - HP[k] - m[i] * PP[k];
        /* B = (V x* Y - Y V x + (Y V) x^) / 2, (f x^) the matrix of [v; w] -> [w x f_lin; v x f_lin + w x f_ang]
           (Pinocchio's variation and addForceCrossMatrix), is, with Y V = [p_l; p_a] the body's momentum and
           Y = [m E, -[h]x; [h]x, I], [[0, -[p_l]x], [0, B22]], B22 = ([w]x I - I [w]x - [v]x [h]x -
           [h]x [v]x - [p_a]x) / 2: only p_l and B22 are kept */
        double mom[6], W[9], Vx[9], Hw[9], Pa[9], WI[9], IW[9], VH[9], HV[9];
        inertia_times(m[i], hw[i], Iw[i], V[i], mom);
        memcpy(pl[i], mom, sizeof pl[i]);
        skew(V[i] + 3, W), skew(V[i], Vx), skew(hw[i], Hw), skew(mom + 3, Pa);
        mm(W, Iw[i], WI), mm(Iw[i], W, IW), mm(Vx, Hw, VH), mm(Hw, Vx, HV);
        for (int k = 0; k < 9; ++k) B22[i][k] = 0.5 * (WI[k] - IW[k] - VH[k] - HV[k] - Pa[k]);
    }
    for (int i = n - 1; i >= 0; --i) { /* the subtree sums */
        int parent = ch->parent[i];
        if (parent < 0) continue;
        m[parent] += m[i];
        for (int k = 0; k < 3; ++k) hw[parent][k] += hw[i][k];
        for (int k = 0; k < 9; ++k) Iw[parent][k] += Iw[i][k];
        for (int k = 0; k < 3; ++k) pl[parent][k] += pl[i][k];
        for (int k = 0; k < 9; ++k) B22[parent][k] += B22[i][k];
    }
    /* with k = j (i supports j): C_ij = S_i . F_j, F_j = Yc_j dS_j + Bc_j S_j; with k = i (j supports i):
       C_ij = u_i . dS_j + w_i . S_j, u_i = Yc_i S_i (Yc symmetric), w_i = Bc_i^T S_i */
    double F[MAX_DOF][6], u[MAX_DOF][6], wv[MAX_DOF][6];
    for (int j = 0; j < n; ++j) {
        inertia_times(m[j], hw[j], Iw[j], dS[j], F[j]);
        inertia_times(m[j], hw[j], Iw[j], S[j], u[j]);
        /* Bc S = [S_a x p_l; B22 S_a], Bc^T S = [0; p_l x S_l + B22^T S_a] */
        double t[3], Bs[3], Bts[3];
        const double *Sa = S[j] + 3;
        cross(Sa, pl[j], t);
        mv(B22[j], Sa, Bs);
        mtv(B22[j], Sa, Bts);
        for (int r = 0; r < 3; ++r) F[j][r] += t[r], F[j][3 + r] += Bs[r];
        cross(pl[j], S[j], t);
        for (int r = 0; r < 3; ++r) wv[j][r] = 0.0, wv[j][3 + r] = t[r] + Bts[r];
    }
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j) {
            int k = f->deeper[i][j];
            double value = 0.0;
            if (k == j) {
                for (int r = 0; r < 6; ++r) value += S[i][r] * F[j][r];
            } else if (k == i) {
                for (int r = 0; r < 6; ++r) value += u[i][r] * dS[j][r] + wv[i][r] * S[j][r];
            }
            C[i * n + j] = value;
        }
}

/* The joint inertia H(q) + diag(armature) at the kinematics' q (CRBA, arm_core.c), Cholesky-factored in M
 * (n x n); -1 if not positive definite. */
static int inertia_factor(const fdc_t *f, double armature, double *M) {
    double arm[MAX_DOF];
    for (int i = 0; i < f->n; ++i) arm[i] = armature;
    crba_local(f->chain, f->k.local, M);
    return cholesky_factor(f->n, M, arm);
}

/* The model terms at (q, qd) for the tests: J (6 x n), (H + h b I)^-1 (n x n), C (n x n). */
int fdc_terms(fdc_t *f, const double *q, const double *qd, double b, double *J, double *H_inv, double *C) {
    int n = f->n;
    double M[MAX_DOF * MAX_DOF];
    frame_kinematics(f, q);
    memcpy(J, f->J, 6 * (size_t)n * sizeof(double));
    coriolis_matrix(f, qd, C);
    if (inertia_factor(f, f->h * b, M) != 0) return -1;
    for (int i = 0; i < n * n; ++i) H_inv[i] = i % (n + 1) == 0 ? 1.0 : 0.0;
    cholesky_substitute(n, M, H_inv, n);
    return 0;
}

/* The controlled frame's pose at the bound q into the bound pose array: p (3), R (9). */
void fdc_frame_pose(fdc_t *f) {
    frame_kinematics(f, f->q);
    memcpy(f->pose, f->p, sizeof f->p);
    memcpy(f->pose + 3, f->R, sizeof f->R);
}

/* The target's integration ahead of the cycle (hil.control.fdc.ForwardDynamicsController.step_twist, the
 * ArmController's tick): in = [v (3), w (3): a task twist in the frame's axes; p (3), R (9): the target], the
 * frame's pose that of the kinematics at the bound q. The twist in base axes, R_f v and R_f w, moves the
 * target over dt: p + dt R_f v, pulled back to max_lead from the frame's position when it leads by more (the
 * target's anti-windup: a blocked or speed-limited arm does not leave it running away), and exp(dt R_f w) R,
 * in rig.vec3's operations and order (mv, exp3, mm); written into the bound target, then fdc_step. */
int fdc_step(fdc_t *f, double dt);

int fdc_step_twist(fdc_t *f, const double *in, double dt, double max_lead) {
    frame_kinematics(f, f->q);
    double v[3], w[3], moved[3], lead[3], dw[3], E[9];
    mv(f->R, in, v);
    mv(f->R, in + 3, w);
    for (int i = 0; i < 3; ++i) moved[i] = in[6 + i] + dt * v[i];
    for (int i = 0; i < 3; ++i) lead[i] = moved[i] - f->p[i];
    double lead_norm = sqrt(lead[0] * lead[0] + lead[1] * lead[1] + lead[2] * lead[2]);
    if (lead_norm > max_lead) {
        double scale = max_lead / lead_norm;
        for (int i = 0; i < 3; ++i) moved[i] = f->p[i] + scale * lead[i];
    }
    for (int i = 0; i < 3; ++i) dw[i] = dt * w[i];
    so3_exp(dw, E);
    double *target = (double *)f->target; /* the owner's writable array, which fdc_step reads */
    memcpy(target, moved, sizeof moved);
    mm(E, in + 9, target + 3);
    return fdc_step(f, dt);
}

/* --- the cycle ------------------------------------------------------------------------------------------- */

/* Paper eq. (5) over one control cycle of dt seconds, from the bound q (the measured configuration), target
 * and the simulated velocity qd_sim; writes qd_sim, q_cmd, qd_cmd and the status. With H, J, C frozen at q,
 * the pose error linearised, e(dq) = e - J_e dq (J_e: J with Jlog3 on its angular rows), G_m = g_m and the
 * damping B = b I implicit, (H + h b I) qd+ = H qd + h (tau_c - c), FZI's explicit Euler steps
 * dq += h qd, qd = c (qd + h qdd) are one linear map of x = [dq; qd; 1],
 *   Phi = [[I, h I, 0],
 *          [-c h M^-1 J^T K J_e, c I - c h M^-1 (J^T D J + C + b I), c h M^-1 J^T K e],
 *          [0, 0, 1]],  M = H + h b I,
 * applied `iterations` times to [0; qd_sim; 1] (its block rows: no per-call cost in C, so k products by the
 * 2n-column middle rows beat log2 k squarings of the (2n+1)^2 matrix). Then the limits: the velocity the
 * simulation carries is scaled into qd_limit, the goal q + dq clamped into [q_min, q_max], the step from
 * the previous set point (bound_from_set_point) or from q scaled to qd_limit dt keeping its direction.
 * 0; -1 if H + h b I is not positive definite (a non-finite q): nothing is written then; 1 if the command
 * came out non-finite (written: the owner holds its last safe command instead). */
int fdc_step(fdc_t *f, double dt) {
    int n = f->n, w = 2 * n + 1;
    const double *q = f->q, *p_t = f->target, *R_t = f->target + 3;
    frame_kinematics(f, q);
    const double *J = f->J;
    /* the pose error and its linearisation: d e / d dq = -[I, 0; 0, Jlog3(R_t R^T)] J */
    double E[9], log_E[3], Jl[9], e[6], Je[6 * MAX_DOF];
    mmt(R_t, f->R, E);
    so3_log(E, log_E);
    jlog3(sqrt(dot(log_E, log_E)), log_E, Jl);
    fdc_pose_error(f->p, f->R, p_t, R_t, f->max_position, f->max_angle, e);
    for (int i = 0; i < n; ++i) {
        for (int r = 0; r < 3; ++r) Je[r * n + i] = J[r * n + i];
        for (int r = 0; r < 3; ++r)
            Je[(3 + r) * n + i] = Jl[3 * r] * J[3 * n + i] + Jl[3 * r + 1] * J[4 * n + i] + Jl[3 * r + 2] * J[5 * n + i];
    }
    /* eq. (6): J^T J - sigma_n^2 I positive definite (the Cholesky succeeds) iff sigma_min > sigma_n, where b
       is negligible (below the negligible damping): applied as 0; else b from the SVD's sigma_min */
    double JtJ[MAX_DOF * MAX_DOF], shift[MAX_DOF], b = 0.0, sigma = NAN;
    for (int i = 0; i < n; ++i) {
        shift[i] = -f->sigma_negligible_sq;
        for (int j = 0; j <= i; ++j) {
            double s = 0.0;
            for (int r = 0; r < 6; ++r) s += J[r * n + i] * J[r * n + j];
            JtJ[i * n + j] = JtJ[j * n + i] = s;
        }
    }
    if (cholesky_factor(n, JtJ, shift) != 0) {
        sigma = fdc_sigma_min(6, n, J);
        b = fdc_singularity_damping(sigma, f->b_max, f->a);
    }
    /* Phi's middle rows: M^-1 [J^T K J_e, J^T D J + C + b I, J^T K e] */
    double X[MAX_DOF * (2 * MAX_DOF + 1)], C[MAX_DOF * MAX_DOF], M[MAX_DOF * MAX_DOF];
    coriolis_matrix(f, f->qd_sim, C);
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
            double a = 0.0, d = 0.0;
            for (int r = 0; r < 6; ++r) {
                a += J[r * n + i] * f->K[r] * Je[r * n + j];
                d += J[r * n + i] * f->D[r] * J[r * n + j];
            }
            X[i * w + j] = a;
            X[i * w + n + j] = d + C[i * n + j] + (i == j ? b : 0.0);
        }
        double g = 0.0;
        for (int r = 0; r < 6; ++r) g += J[r * n + i] * f->K[r] * e[r];
        X[i * w + 2 * n] = g;
    }
    if (inertia_factor(f, f->h * b, M) != 0) return -1; /* no command: nothing written (the owner holds) */
    cholesky_substitute(n, M, X, w);
    double h = f->h, c = f->c, ch = c * h;
    for (int i = 0; i < n; ++i) { /* X becomes Phi's middle rows */
        for (int j = 0; j < n; ++j) X[i * w + j] = -ch * X[i * w + j];
        for (int j = 0; j < n; ++j) X[i * w + n + j] = (i == j ? c : 0.0) - ch * X[i * w + n + j];
        X[i * w + 2 * n] = ch * X[i * w + 2 * n];
    }
    double x[2 * MAX_DOF], y[2 * MAX_DOF]; /* [dq; qd] */
    for (int i = 0; i < n; ++i) x[i] = 0.0, x[n + i] = f->qd_sim[i];
    for (int it = 0; it < f->iterations; ++it) {
        for (int i = 0; i < n; ++i) {
            y[i] = x[i] + h * x[n + i];
            double s = X[i * w + 2 * n];
            for (int j = 0; j < 2 * n; ++j) s += X[i * w + j] * x[j];
            y[n + i] = s;
        }
        memcpy(x, y, 2 * (size_t)n * sizeof(double));
    }
    /* the limits (hil/control/fdc.py's doc): the carried velocity within qd_limit, in simulated time */
    double ratio = 0.0;
    for (int i = 0; i < n; ++i) {
        double r = fabs(x[n + i]) / f->qd_limit[i];
        if (r > ratio) ratio = r;
    }
    for (int i = 0; i < n; ++i) f->qd_sim[i] = ratio > 1.0 ? x[n + i] / ratio : x[n + i];
    /* the goal within the position limits, the step from the previous set point or q within qd_limit dt */
    double step[MAX_DOF];
    const double *q_prev = f->bound_from_set_point ? f->q_cmd : q;
    ratio = 0.0;
    for (int i = 0; i < n; ++i) {
        double goal = q[i] + x[i];
        goal = goal < f->q_min[i] ? f->q_min[i] : goal;
        goal = goal > f->q_max[i] ? f->q_max[i] : goal;
        step[i] = goal - q_prev[i];
        double r = fabs(step[i]) / f->qd_limit[i];
        if (r > ratio) ratio = r;
    }
    ratio = ratio / dt;
    int saturated = ratio > 1.0;
    double scale = (1.0 - 1e-12) / ratio; /* keeping the direction; the margin absorbs the rounding of / dt */
    double sum = 0.0; /* any NaN or inf of the command makes it non-finite */
    for (int i = 0; i < n; ++i) {
        double s = saturated ? step[i] * scale : step[i];
        f->q_cmd[i] = q_prev[i] + s;
        f->qd_cmd[i] = s / dt;
        sum += f->q_cmd[i] + f->qd_cmd[i];
    }
    f->status[S_DAMPING] = b;
    f->status[S_SATURATED] = saturated;
    f->status[S_SIGMA_MIN] = sigma;
    return isfinite(sum) ? 0 : 1;
}
