/* The base-placement problem's candidate evaluation (hil.planning.placement.BasePlacementProblem), one
 * (candidate, trajectory point) at a time: the closed-form UR IK of one branch (hil.planning.ik:
 * ur_ik_components, nearest_turn_within_limits), the geometric Jacobian from the IK's frames
 * (jacobian_from_frames), the sigma_min screen and the directional index of paper eq. (8)
 * (hil.planning.manipulability: contact_gram, batched_cholesky, inverse_diagonal, _index_from_gram).
 *
 * Bit for bit the numpy path: every expression below is the numpy one, the same IEEE operations in the same
 * order (compiled with -ffp-contract=off, so no fused multiply-adds, and -fno-builtin, so that libm's sin,
 * cos, acos, atan2 and hypot are called as numpy calls them); sums run in the order numpy's einsum and
 * matmul accumulate batch-last operands (an accumulator from 0, term by term). The caller checks the
 * equality on its problem before it trusts this path (hil.planning.placement, built by
 * hil.planning.native with -O3: the vectoriser only puts independent lanes side by side). */

#include <math.h>

/* sqrt is correctly rounded (IEEE 754), in libm as in numpy's SIMD loops: the instruction, not the call */
#define sqrt __builtin_sqrt

static const double PI = 3.141592653589793;
static const double SINGULAR_S5 = 1e-9;

/* params (doubles): */
enum {
    P_D1, P_A2, P_A3, P_D4, P_D5, P_D6, /* DH */
    P_SHOULDER, P_ELBOW, P_WRIST,       /* branch signs */
    P_THETA6_REF,                       /* theta6 at the wrist singularity */
    P_Q_REF = 10, P_Q_MIN = 16, P_Q_MAX = 22,
    P_FLOOR2 = 28,                      /* sigma_floor^2 */
    P_FORCE_W = 29,                     /* eq. (8)'s force weights per contact axis (mask / L^2) */
    P_ORDER = 35,                       /* the Cholesky's axis order, velocity axes last */
    P_N_VELOCITY = 41,                  /* the number of velocity axes */
    P_VELOCITY_SCALE = 42,              /* their scales (L^2 on linear axes), up to 6 */
    P_F_W = 48, P_V_W = 49,
    N_PARAMS = 50
};

/* per trajectory point (doubles): the tool0 target's axes x6, y6, z6 and position p06 in the nominal base,
 * the tcp offset in tool0 axes, the contact rotation R (row-major, R[b][a]) */
enum { PT_X6 = 0, PT_Y6 = 3, PT_Z6 = 6, PT_P06 = 9, PT_TCP = 12, PT_R = 15, N_POINT = 24 };

/* The matrix work runs on blocks of BLOCK IK-feasible points, structure of arrays: entry e of point b is
 * X[e][b]. Every lane computes exactly the scalar expressions (lanes never mix), so the blocks change the
 * speed (independent chains of sqrt and division in flight, SIMD lanes), not the bits. */
#define BLOCK 8
typedef double Mat[36][BLOCK];

/* P A P^T = L L^T of symmetric 6x6 matrices, P the axis order (batched_cholesky: a failed pivot is
 * replaced by 1); positive[b] &= the positive definiteness of A[b]. */
static void cholesky_block(const Mat A, const int order[6], Mat L, int positive[BLOCK]) {
    for (int j = 0; j < 6; ++j) {
        double inv_ljj[BLOCK];
        for (int b = 0; b < BLOCK; ++b) {
            double pivot = A[order[j] * 6 + order[j]][b];
            for (int k = 0; k < j; ++k) pivot = pivot - L[j * 6 + k][b] * L[j * 6 + k][b];
            int ok = pivot > 0.0;
            positive[b] &= ok;
            double l_jj = sqrt(ok ? pivot : 1.0);
            inv_ljj[b] = 1.0 / l_jj;
            L[j * 6 + j][b] = l_jj;
        }
        for (int i = j + 1; i < 6; ++i)
            for (int b = 0; b < BLOCK; ++b) {
                double s = A[order[i] * 6 + order[j]][b];
                for (int k = 0; k < j; ++k) s = s - L[i * 6 + k][b] * L[j * 6 + k][b];
                L[i * 6 + j][b] = s * inv_ljj[b];
            }
    }
}

/* the last `trailing` entries of diag(A^-1) from A's factor L (inverse_diagonal): out[k][b] */
static void inverse_diagonal_block(const Mat L, int trailing, double out[6][BLOCK]) {
    Mat M;
    int first = 6 - trailing;
    for (int i = first; i < 6; ++i) {
        double inv_lii[BLOCK];
        for (int b = 0; b < BLOCK; ++b) inv_lii[b] = 1.0 / L[i * 6 + i][b];
        for (int k = first; k < i; ++k)
            for (int b = 0; b < BLOCK; ++b) {
                double s = L[i * 6 + k][b] * M[k * 6 + k][b];
                for (int j = k + 1; j < i; ++j) s = s + L[i * 6 + j][b] * M[j * 6 + k][b];
                M[i * 6 + k][b] = -s * inv_lii[b];
            }
        for (int b = 0; b < BLOCK; ++b) M[i * 6 + i][b] = inv_lii[b];
    }
    for (int k = first; k < 6; ++k)
        for (int b = 0; b < BLOCK; ++b) {
            double s = M[k * 6 + k][b] * M[k * 6 + k][b];
            for (int i = k + 1; i < 6; ++i) s = s + M[i * 6 + k][b] * M[i * 6 + k][b];
            out[k - first][b] = s;
        }
}

/* G = X X^T: einsum("ikn,jkn->ijn"), whose (i, j) and (j, i) sums are the same products in the same order,
 * so one triangle is computed and mirrored */
static void gram_block(const Mat X, Mat G) {
    for (int i = 0; i < 6; ++i)
        for (int j = 0; j <= i; ++j)
            for (int b = 0; b < BLOCK; ++b) {
                double s = 0.0;
                for (int k = 0; k < 6; ++k) s += X[i * 6 + k][b] * X[j * 6 + k][b];
                G[i * 6 + j][b] = G[j * 6 + i][b] = s;
            }
}

/* One target: the IK (q, reachable, within the limits), and where feasible the tcp Jacobian J (row-major).
 * Returns whether the point is IK-feasible (reachable and within the joint limits). */
static int posture(const double *pt, const double off[3], const double *prm, double q[6], double J[36]) {
    const double d1 = prm[P_D1], a2 = prm[P_A2], a3 = prm[P_A3];
    const double d4 = prm[P_D4], d5 = prm[P_D5], d6 = prm[P_D6];
    const double s_sign = prm[P_SHOULDER], e_sign = prm[P_ELBOW], w_sign = prm[P_WRIST];
    const double *x6 = pt + PT_X6, *y6 = pt + PT_Y6, *z6 = pt + PT_Z6;
    double p06[3], p05[3], p04[3], minus_z4[3], x4[3];
    for (int r = 0; r < 3; ++r) p06[r] = pt[PT_P06 + r] - off[r];
    for (int r = 0; r < 3; ++r) p05[r] = p06[r] - d6 * z6[r];
    double phi = acos(d4 / hypot(p05[0], p05[1]));
    double theta1 = atan2(p05[1], p05[0]) + (s_sign * phi + PI / 2.0);
    double s1 = sin(theta1), c1 = cos(theta1);

    double c5 = (p06[0] * s1 - p06[1] * c1 - d4) / d6;
    double theta5 = w_sign * acos(c5);
    double s5 = w_sign * sqrt(1.0 - c5 * c5);

    int singular = fabs(s5) < SINGULAR_S5;
    double safe_s5 = singular ? 1.0 : s5;
    double theta6 = atan2((c1 * y6[1] - s1 * y6[0]) / safe_s5, (s1 * x6[0] - c1 * x6[1]) / safe_s5);
    if (singular) theta6 = prm[P_THETA6_REF];
    double s6 = sin(theta6), c6 = cos(theta6);

    for (int r = 0; r < 3; ++r) minus_z4[r] = s6 * x6[r] + c6 * y6[r];
    for (int r = 0; r < 3; ++r) p04[r] = p05[r] + d5 * minus_z4[r];
    double x14 = c1 * p04[0] + s1 * p04[1];
    double y14 = p04[2] - d1;
    double c3 = (x14 * x14 + y14 * y14 - (a2 * a2 + a3 * a3)) / (2.0 * a2 * a3);
    double theta3 = e_sign * acos(c3);
    double u = a2 + a3 * c3, v = a3 * (e_sign * sqrt(1.0 - c3 * c3));
    double Y = y14 * u - x14 * v, X = x14 * u + y14 * v;
    double theta2 = atan2(Y, X);

    for (int r = 0; r < 3; ++r) x4[r] = c5 * (c6 * x6[r] - s6 * y6[r]) - s5 * z6[r];
    double theta4 = atan2(x4[2], c1 * x4[0] + s1 * x4[1]) - theta2 - theta3;

    if (isnan(theta1 + theta5 + theta3)) {
        for (int k = 0; k < 6; ++k) q[k] = NAN;
        return 0;
    }
    q[0] = theta1, q[1] = theta2, q[2] = theta3, q[3] = theta4, q[4] = theta5, q[5] = theta6;

    /* nearest_turn_within_limits */
    int within = 1;
    for (int k = 0; k < 6; ++k) {
        double qk = q[k] + (2.0 * PI) * rint((prm[P_Q_REF + k] - q[k]) * (0.5 / PI));
        double lo = prm[P_Q_MIN + k], hi = prm[P_Q_MAX + k];
        if (qk > hi) qk = qk - 2.0 * PI;
        if (qk < lo) qk = qk + 2.0 * PI;
        within &= (qk >= lo) & (qk <= hi);
        q[k] = qk;
    }
    if (!within) {
        for (int k = 0; k < 6; ++k) q[k] = NAN;
        return 0;
    }

    /* the frames (ur_ik_components) and the Jacobian at the tcp (jacobian_from_frames) */
    double z1[3] = {s1, -c1, 0.0};
    double p3[3], p2[3], p_tcp[3];
    for (int r = 0; r < 3; ++r) p3[r] = p04[r] - d4 * z1[r];
    double a2_h = a2 / hypot(X, Y);
    double a2c2 = a2_h * X;
    p2[0] = c1 * a2c2, p2[1] = s1 * a2c2, p2[2] = d1 + a2_h * Y;
    const double p1[3] = {0.0, 0.0, d1};
    for (int r = 0; r < 3; ++r) p_tcp[r] = p06[r] + pt[PT_TCP + r];
    double z4[3] = {-minus_z4[0], -minus_z4[1], -minus_z4[2]};
    const double *z[5] = {z1, z1, z1, z4, z6};
    const double *origin[5] = {p1, p2, p3, p04, p05};
    J[0 * 6 + 0] = -p_tcp[1], J[1 * 6 + 0] = p_tcp[0], J[2 * 6 + 0] = 0.0;
    J[3 * 6 + 0] = 0.0, J[4 * 6 + 0] = 0.0, J[5 * 6 + 0] = 1.0;
    for (int c = 0; c < 5; ++c) {
        const double *zc = z[c];
        double r0 = p_tcp[0] - origin[c][0], r1 = p_tcp[1] - origin[c][1], r2 = p_tcp[2] - origin[c][2];
        J[0 * 6 + c + 1] = zc[1] * r2 - zc[2] * r1;
        J[1 * 6 + c + 1] = zc[2] * r0 - zc[0] * r2;
        J[2 * 6 + c + 1] = zc[0] * r1 - zc[1] * r0;
        J[3 * 6 + c + 1] = zc[0], J[4 * 6 + c + 1] = zc[1], J[5 * 6 + c + 1] = zc[2];
    }
    return 1;
}

/* The points gathered for the matrix work: their Jacobians, contact rotations and output index. */
typedef struct {
    Mat J;
    const double *R[BLOCK];
    int index[BLOCK];
    int n;
} Block;

/* Eq. (8) where sigma_min(J) >= floor (directional_index_screened): regular[b], o[b] (0 where irregular) */
static void screened_index_block(const Block *blk, const double *prm, int regular[BLOCK], double o[BLOCK]) {
    Mat Jc, A, S, L;
    double inv_diag[6][BLOCK];
    int order[6], unused[BLOCK];
    for (int k = 0; k < 6; ++k) order[k] = (int)prm[P_ORDER + k];
    /* J_c = blockdiag(R, R)^T J: row h*3+a is sum_b R[b][a] J[h*3+b] (contact_gram's first einsum) */
    for (int h = 0; h < 2; ++h)
        for (int a = 0; a < 3; ++a)
            for (int c = 0; c < 6; ++c)
                for (int b = 0; b < BLOCK; ++b) {
                    const double *R = blk->R[b];
                    double s = 0.0;
                    for (int r = 0; r < 3; ++r) s += R[r * 3 + a] * blk->J[(h * 3 + r) * 6 + c][b];
                    Jc[(h * 3 + a) * 6 + c][b] = s;
                }
    gram_block(Jc, A);
    for (int e = 0; e < 36; ++e)
        for (int b = 0; b < BLOCK; ++b) S[e][b] = A[e][b];
    for (int k = 0; k < 6; ++k)
        for (int b = 0; b < BLOCK; ++b) S[k * 6 + k][b] -= prm[P_FLOOR2];
    for (int b = 0; b < BLOCK; ++b) regular[b] = 1, unused[b] = 1;
    cholesky_block(S, order, L, regular);
    int n_velocity = (int)prm[P_N_VELOCITY];
    cholesky_block(A, order, L, unused);
    inverse_diagonal_block(L, n_velocity, inv_diag);
    for (int b = 0; b < BLOCK; ++b) {
        double force_term = 0.0;
        for (int k = 0; k < 6; ++k) force_term += A[k * 6 + k][b] * prm[P_FORCE_W + k];
        double velocity_term = 0.0;
        for (int k = 0; k < n_velocity; ++k) velocity_term += prm[P_VELOCITY_SCALE + k] * inv_diag[k][b];
        o[b] = regular[b] ? prm[P_F_W] * force_term + prm[P_V_W] * velocity_term : 0.0;
    }
}

/* sigma_min(J) >= floor (sigma_min_at_least): positive[b] */
static void sigma_floor_block(const Block *blk, const double *prm, int positive[BLOCK]) {
    static const int identity[6] = {0, 1, 2, 3, 4, 5};
    Mat A, L;
    gram_block(blk->J, A);
    for (int k = 0; k < 6; ++k)
        for (int b = 0; b < BLOCK; ++b) A[k * 6 + k][b] -= prm[P_FLOOR2];
    for (int b = 0; b < BLOCK; ++b) positive[b] = 1;
    cholesky_block(A, identity, L, positive);
}

/* the matrix work of a block's points; the lanes past blk->n repeat its first point (results unused) */
static void flush(Block *blk, int m, const double *prm, int mode, double *o, unsigned char *ok,
                  unsigned char *feasible) {
    if (blk->n == 0) return;
    for (int b = blk->n; b < BLOCK; ++b) {
        for (int e = 0; e < 36; ++e) blk->J[e][b] = blk->J[e][0];
        blk->R[b] = blk->R[0];
    }
    int regular[BLOCK];
    double o_b[BLOCK];
    if (mode == 0) {
        screened_index_block(blk, prm, regular, o_b);
        for (int b = 0; b < blk->n; ++b) {
            o[blk->index[b]] = o_b[b];
            ok[blk->index[b]] = (unsigned char)regular[b];
        }
    } else {
        sigma_floor_block(blk, prm, regular);
        for (int b = 0; b < blk->n; ++b)
            if (!regular[b]) feasible[blk->index[b] / m] = 0;
    }
    blk->n = 0;
}

/* n candidates (offsets (n, 3)) along m points (points (m, N_POINT)).
 * mode 0 (BasePlacementProblem.evaluate): o (n, m), ok (n, m) (IK-feasible and regular), q (n, m, 6) (NaN
 * where the IK failed; kept where only the sigma_min screen failed).
 * mode 1 (BasePlacementProblem.feasible): feasible (n,) = every point IK-feasible and regular.
 * Returns the number of IK-feasible (candidate, point) pairs. */
int placement_batch(int n, int m, const double *offsets, const double *points, const double *prm, int mode,
                    double *o, unsigned char *ok, double *q, unsigned char *feasible) {
    int ik_feasible = 0;
    Block blk;
    blk.n = 0;
    for (int i = 0; i < n; ++i) {
        double off[3] = {offsets[i * 3], offsets[i * 3 + 1], offsets[i * 3 + 2]};
        int finite = isfinite(off[0]) && isfinite(off[1]) && isfinite(off[2]);
        if (!finite) off[0] = off[1] = off[2] = 0.0;
        if (mode == 1) feasible[i] = 1;
        for (int j = 0; j < m; ++j) {
            const double *pt = points + j * N_POINT;
            double qj[6], J[36];
            int point_ok = posture(pt, off, prm, qj, J) && finite;
            if (mode == 0) {
                for (int k = 0; k < 6; ++k) q[(i * m + j) * 6 + k] = point_ok ? qj[k] : NAN;
                o[i * m + j] = 0.0;
                ok[i * m + j] = 0;
            }
            if (!point_ok) {
                if (mode == 1) feasible[i] = 0;
                continue;
            }
            ++ik_feasible;
            for (int e = 0; e < 36; ++e) blk.J[e][blk.n] = J[e];
            blk.R[blk.n] = pt + PT_R;
            blk.index[blk.n] = i * m + j;
            if (++blk.n == BLOCK) flush(&blk, m, prm, mode, o, ok, feasible);
        }
    }
    flush(&blk, m, prm, mode, o, ok, feasible);
    return ik_feasible;
}
