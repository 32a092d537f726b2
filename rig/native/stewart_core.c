/* The Stewart platform's kinematics (rig.stewart.geometry): the legs of a pose and the forward kinematics by
 * Newton's method, for the simulated controller's 33 Hz cycle.
 *
 * A platform is described by its anchors, flat: per leg i, the platform anchor P_i (platform frame) then the
 * base anchor B_i (base frame), STEWART_ANCHORS doubles. A pose is (p, R): the platform in the base frame,
 * R row-major.
 *
 * The legs are computed operation for operation as rig.stewart.geometry's Python did (the same numbers);
 * the Newton step solves J dx = residual by Gaussian elimination with partial pivoting (LAPACK dgetf2's
 * algorithm, unblocked), which differs from LAPACK's dgesv in the last bits of the step only. */
#include <math.h>
#include <string.h>

#include "core.h"

enum { STEWART_LEGS = 6, STEWART_ANCHORS = 36 };

/* Per leg: the platform anchor's arm R P_i (3), the leg vector p + R P_i - B_i (3) and its length. */
void stewart_legs(const double *anchors, const double p[3], const double R[9], double *arms, double *vectors,
                  double *lengths) {
    for (int i = 0; i < STEWART_LEGS; ++i) {
        const double *P = anchors + 6 * i, *B = P + 3;
        double u = R[0] * P[0] + R[1] * P[1] + R[2] * P[2];
        double v = R[3] * P[0] + R[4] * P[1] + R[5] * P[2];
        double w = R[6] * P[0] + R[7] * P[1] + R[8] * P[2];
        double lx = p[0] + u - B[0], ly = p[1] + v - B[1], lz = p[2] + w - B[2];
        arms[3 * i] = u, arms[3 * i + 1] = v, arms[3 * i + 2] = w;
        vectors[3 * i] = lx, vectors[3 * i + 1] = ly, vectors[3 * i + 2] = lz;
        lengths[i] = sqrt(lx * lx + ly * ly + lz * lz);
    }
}

/* The legs' lengths of the pose given as [x, y, z, roll, pitch, yaw] (the DBC's pose signals): R =
 * Rz(yaw) Ry(pitch) Rx(roll) written as rig.vec3.rpy_rows computes it (libm's cos and sin, its products in
 * its order: the same R), then stewart_legs. */
void stewart_pose_legs(const double *anchors, const double pose[6], double *lengths) {
    double cr = cos(pose[3]), cp = cos(pose[4]), cy = cos(pose[5]);
    double sr = sin(pose[3]), sp = sin(pose[4]), sy = sin(pose[5]);
    double R[9] = {cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
                   sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
                   -sp,     cp * sr,                cp * cr};
    double arms[18], vectors[18];
    stewart_legs(anchors, pose, R, arms, vectors, lengths);
}

/* The leg-rate Jacobian's rows [n_i^T, ((R P_i) x n_i)^T], row-major 6x6 (geometry._jacobian). */
static void stewart_jacobian(const double *arms, const double *vectors, const double *lengths, double *J) {
    for (int i = 0; i < STEWART_LEGS; ++i) {
        const double *a = arms + 3 * i, *l = vectors + 3 * i;
        double n0 = l[0] / lengths[i], n1 = l[1] / lengths[i], n2 = l[2] / lengths[i];
        double *row = J + 6 * i;
        row[0] = n0, row[1] = n1, row[2] = n2;
        row[3] = a[1] * n2 - a[2] * n1, row[4] = a[2] * n0 - a[0] * n2, row[5] = a[0] * n1 - a[1] * n0;
    }
}

/* Solves A x = b in place (A 6x6 row-major, overwritten by its LU factors; b becomes x) by Gaussian
 * elimination with partial pivoting. 0, or 1 if a pivot is exactly zero (A singular, as LAPACK's info > 0). */
static int solve6(double *A, double *b) {
    for (int k = 0; k < STEWART_LEGS; ++k) {
        int pivot = k;
        for (int i = k + 1; i < STEWART_LEGS; ++i)
            if (fabs(A[6 * i + k]) > fabs(A[6 * pivot + k])) pivot = i;
        if (A[6 * pivot + k] == 0.0) return 1;
        if (pivot != k) {
            double row[STEWART_LEGS], t = b[k];
            memcpy(row, A + 6 * k, sizeof row);
            memcpy(A + 6 * k, A + 6 * pivot, sizeof row);
            memcpy(A + 6 * pivot, row, sizeof row);
            b[k] = b[pivot], b[pivot] = t;
        }
        for (int i = k + 1; i < STEWART_LEGS; ++i) {
            double m = A[6 * i + k] / A[6 * k + k];
            for (int j = k + 1; j < STEWART_LEGS; ++j) A[6 * i + j] -= m * A[6 * k + j];
            b[i] -= m * b[k];
        }
    }
    for (int k = STEWART_LEGS - 1; k >= 0; --k) {
        double s = b[k];
        for (int j = k + 1; j < STEWART_LEGS; ++j) s -= A[6 * k + j] * b[j];
        b[k] = s / A[6 * k + k];
    }
    return 0;
}

/* The largest |target_i - length_i| of the pose (p, R) (NaN if any is NaN), the residual into residual[6]. */
static double stewart_residual(const double *anchors, const double *targets, const double p[3],
                               const double R[9], double *arms, double *vectors, double *lengths,
                               double *residual) {
    double worst = 0.0;
    stewart_legs(anchors, p, R, arms, vectors, lengths);
    for (int i = 0; i < STEWART_LEGS; ++i) {
        residual[i] = targets[i] - lengths[i];
        if (isnan(residual[i])) return NAN; /* (a diverged iterate: never below tol) */
        if (fabs(residual[i]) > worst) worst = fabs(residual[i]);
    }
    return worst;
}

/* Forward kinematics: from the pose (p, R) (in/out), Newton's method on the legs towards the leg lengths
 * ``targets``: each iteration solves J dx = l - IK(pose) and moves the pose by dx = [dp; dtheta] (base axes:
 * p + dp, exp([dtheta]x) R), until max |l - IK| < tol (the test before each step, as
 * geometry.forward_kinematics_floats). Returns 0 converged, 1 not converged in max_iterations (the pose is
 * the last iterate), 2 if J is singular at the pose written back (the caller takes a least-squares step
 * there and calls again); *iterations counts the steps taken, *worst is the last residual tested. */
int stewart_forward_kinematics(const double *anchors, const double *targets, double p[3], double R[9], double tol,
                               int max_iterations, int *iterations, double *worst) {
    double arms[18], vectors[18], lengths[6], residual[6], J[36], E[9];
    *iterations = 0;
    for (int k = 0; k < max_iterations; ++k) {
        *worst = stewart_residual(anchors, targets, p, R, arms, vectors, lengths, residual);
        if (*worst < tol) return 0;
        stewart_jacobian(arms, vectors, lengths, J);
        if (solve6(J, residual)) return 2;
        for (int j = 0; j < 3; ++j) p[j] = p[j] + residual[j];
        so3_exp(residual + 3, E);
        mm(E, R, R);
        *iterations = k + 1;
    }
    *worst = stewart_residual(anchors, targets, p, R, arms, vectors, lengths, residual);
    return *worst < tol ? 0 : 1;
}

/* The simulated controller's actuators over one cycle (rig.stewart.simulated's _move_actuators), then the
 * forward kinematics of the legs reached: each leg i moves by the first-order lag step
 * gain (target_i - length_i), clamped to [-max_step, max_step] (0 for a leg whose bit is set in `stuck`), and
 * is held within [leg_min, leg_max] (limits: gain, max_step, leg_min, leg_max). The clamps compare as
 * Python's min(max(x, low), high) does (max keeps x unless low > x, min keeps it unless high < it), so the
 * legs are Python's to the bit. Then stewart_forward_kinematics from (p, R) to the new legs (its return
 * value; the legs are written back to legs[6] first). */
int stewart_actuate(const double *anchors, double *legs, const double *targets, int stuck, const double *limits,
                    double p[3], double R[9], double tol, int max_iterations, int *iterations, double *worst) {
    double gain = limits[0], max_step = limits[1], shortest = limits[2], longest = limits[3];
    for (int i = 0; i < STEWART_LEGS; ++i) {
        double step = 0.0;
        if (!((stuck >> i) & 1)) {
            double s = gain * (targets[i] - legs[i]);
            s = -max_step > s ? -max_step : s;
            step = max_step < s ? max_step : s;
        }
        double x = legs[i] + step;
        x = shortest > x ? shortest : x;
        legs[i] = longest < x ? longest : x;
    }
    return stewart_forward_kinematics(anchors, legs, p, R, tol, max_iterations, iterations, worst);
}

/* --- the platform's CAN payloads (rig.stewart.protocol) -------------------------------------------------- */

/* Writes the 8-byte payloads of `messages` DBC messages of the platform's protocol (rig.stewart.protocol:
 * MessageLayout.write_values, cantools' strict encode inlined) into out[8 * messages], from their physical
 * values (the messages' value signals one after the other) and the rolling counter (0-15, the low nibble of
 * byte 6); byte 7 is the checksum, (sum of bytes 0-6 + frame id low byte + high byte) mod 256, XOR 0xFF.
 *
 * `plan` describes the messages, per message: its value signal count n, its frame id's byte sum, then per
 * signal STEWART_CAN_SIGNAL doubles: scale, offset, the encode range's low and high end, the signal's first
 * bit and length (little endian), 1 for a plain integer (IdentityConversion: raw = round(value)). The raw
 * value is round((value - offset) / scale), half to even as Python's round (nearbyint in the default
 * rounding mode), its low `length` bits (two's complement) placed at the signal's bits. Only signals whose
 * raw values fit their bits for every value in the range are planned (the caller's MessageLayout checks).
 * Returns 0, or 1 + the index of the first value outside its range (NaN included): nothing is written
 * after it, and the caller encodes those messages itself (cantools' error, or a value table's raw value). */
enum { STEWART_CAN_SIGNAL = 7, STEWART_CAN_PAYLOAD = 8 };

int stewart_can_write(const double *plan, int messages, const double *values, int counter, unsigned char *out) {
    int k = 0;
    for (int m = 0; m < messages; ++m) {
        int n = (int)plan[0];
        unsigned sum = (unsigned)plan[1];
        unsigned long long bits = (unsigned long long)(counter & 0x0F) << 48;
        plan += 2;
        for (int i = 0; i < n; ++i, ++k, plan += STEWART_CAN_SIGNAL) {
            double value = values[k];
            if (!(plan[2] <= value && value <= plan[3])) return k + 1;
            double raw = plan[6] != 0.0 ? nearbyint(value) : nearbyint((value - plan[1]) / plan[0]);
            int shift = (int)plan[4], length = (int)plan[5];
            unsigned long long mask = length >= 64 ? ~0ULL : (1ULL << length) - 1;
            bits |= ((unsigned long long)(long long)raw & mask) << shift;
        }
        unsigned char *payload = out + STEWART_CAN_PAYLOAD * m;
        for (int b = 0; b < 7; ++b) {
            payload[b] = (unsigned char)(bits >> (8 * b));
            sum += payload[b];
        }
        payload[7] = (unsigned char)((sum & 0xFF) ^ 0xFF);
    }
    return 0;
}
