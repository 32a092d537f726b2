/* The run log's numbers (hil.log.json_text, hil.log.schemas): the shortest round-trip text of doubles, as
 * Python's repr(float) writes it, and a transform's translation and quaternion as that text.
 *
 * The digits are Ryu's (Ulf Adams, "Ryu: fast float-to-string conversion", PLDI 2018; the reference
 * implementation's d2s.c, Apache-2.0/Boost, restated here): the shortest decimal in the double's rounding
 * interval (its bounds included when the significand is even, as round-half-even parsing reads them), and of
 * those the closest to the double, ties to an even last digit: the digits CPython's repr takes from David
 * Gay's dtoa in mode 0. The layout is CPython's (Python/pystrtod.c, format_float_short, 'r' with
 * Py_DTSF_ADD_DOT_0): positional when the decimal point's position decpt (value = 0.d1d2... x 10^decpt)
 * is in -4 < decpt <= 16, with ".0" after an integer; else d.ddde+XX, at least two exponent digits.
 *
 * A CPython extension module (``log_core``: texts, join, transform_texts, init), loaded by hil.log.native, not a ctypes
 * library as the rest of rig/native: a row of a message is a few numbers, and a ctypes call with its
 * conversions costs more than the reprs it saves. The power-of-5 tables (125-bit splits of 5^i and of
 * 2^k / 5^i) are computed exactly by the loader with Python integers and handed over once by init; the
 * loader checks the output against repr() on a sample before it uses it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <string.h>

typedef unsigned __int128 u128;

#define MANTISSA_BITS 52
#define EXPONENT_BITS 11
#define BIAS 1023
#define POW5_INV_BITCOUNT 125
#define POW5_BITCOUNT 125
#define POW5_INV_TABLE_SIZE 342
#define POW5_TABLE_SIZE 326

static uint64_t pow5_inv_split[POW5_INV_TABLE_SIZE][2]; /* [low, high] 64-bit halves */
static uint64_t pow5_split[POW5_TABLE_SIZE][2];
static int initialised = 0;

static inline uint32_t pow5bits(int32_t e) { return (uint32_t)(((e * 1217359) >> 19) + 1); }
static inline uint32_t log10_pow2(int32_t e) { return (uint32_t)((e * 78913) >> 18); }
static inline uint32_t log10_pow5(int32_t e) { return (uint32_t)((e * 732923) >> 20); }

static inline uint32_t pow5_factor(uint64_t v)
{
    uint32_t count = 0;
    while (v != 0 && v % 5 == 0) {
        v /= 5;
        ++count;
    }
    return count;
}

static inline int multiple_of_pow5(uint64_t v, uint32_t p) { return pow5_factor(v) >= p; }
static inline int multiple_of_pow2(uint64_t v, uint32_t p) { return (v & ((1ull << p) - 1)) == 0; }

static inline uint64_t mul_shift(uint64_t m, const uint64_t *mul, int32_t j)
{
    const u128 b0 = (u128)m * mul[0];
    const u128 b2 = (u128)m * mul[1];
    return (uint64_t)(((b0 >> 64) + b2) >> (j - 64));
}

/* The shortest, closest decimal (*digits x 10^*exponent) of a finite, nonzero double's bits. */
static void shortest(uint64_t ieee_mantissa, uint32_t ieee_exponent, uint64_t *digits, int32_t *exponent)
{
    int32_t e2;
    uint64_t m2;
    if (ieee_exponent == 0) {
        e2 = 1 - BIAS - MANTISSA_BITS - 2;
        m2 = ieee_mantissa;
    } else {
        e2 = (int32_t)ieee_exponent - BIAS - MANTISSA_BITS - 2;
        m2 = (1ull << MANTISSA_BITS) | ieee_mantissa;
    }
    const int accept_bounds = (m2 & 1) == 0;
    const uint64_t mv = 4 * m2;
    const uint32_t mm_shift = ieee_mantissa != 0 || ieee_exponent <= 1;

    uint64_t vr, vp, vm;
    int32_t e10;
    int vm_trailing_zeros = 0, vr_trailing_zeros = 0;
    if (e2 >= 0) {
        const uint32_t q = log10_pow2(e2) - (e2 > 3);
        e10 = (int32_t)q;
        const int32_t k = POW5_INV_BITCOUNT + (int32_t)pow5bits((int32_t)q) - 1;
        const int32_t i = -e2 + (int32_t)q + k;
        vr = mul_shift(4 * m2, pow5_inv_split[q], i);
        vp = mul_shift(4 * m2 + 2, pow5_inv_split[q], i);
        vm = mul_shift(4 * m2 - 1 - mm_shift, pow5_inv_split[q], i);
        if (q <= 21) {
            if (mv % 5 == 0)
                vr_trailing_zeros = multiple_of_pow5(mv, q);
            else if (accept_bounds)
                vm_trailing_zeros = multiple_of_pow5(mv - 1 - mm_shift, q);
            else
                vp -= (uint64_t)multiple_of_pow5(mv + 2, q);
        }
    } else {
        const uint32_t q = log10_pow5(-e2) - (-e2 > 1);
        e10 = (int32_t)q + e2;
        const int32_t i = -e2 - (int32_t)q;
        const int32_t k = (int32_t)pow5bits(i) - POW5_BITCOUNT;
        const int32_t j = (int32_t)q - k;
        vr = mul_shift(4 * m2, pow5_split[i], j);
        vp = mul_shift(4 * m2 + 2, pow5_split[i], j);
        vm = mul_shift(4 * m2 - 1 - mm_shift, pow5_split[i], j);
        if (q <= 1) {
            vr_trailing_zeros = 1;
            if (accept_bounds)
                vm_trailing_zeros = mm_shift == 1;
            else
                --vp;
        } else if (q < 63) {
            vr_trailing_zeros = multiple_of_pow2(mv, q);
        }
    }

    int32_t removed = 0;
    uint32_t last_removed = 0;
    uint64_t output;
    if (vm_trailing_zeros || vr_trailing_zeros) {
        for (;;) {
            const uint64_t vp10 = vp / 10, vm10 = vm / 10;
            if (vp10 <= vm10)
                break;
            const uint32_t vm_mod10 = (uint32_t)(vm - 10 * vm10);
            const uint64_t vr10 = vr / 10;
            const uint32_t vr_mod10 = (uint32_t)(vr - 10 * vr10);
            vm_trailing_zeros &= vm_mod10 == 0;
            vr_trailing_zeros &= last_removed == 0;
            last_removed = vr_mod10;
            vr = vr10;
            vp = vp10;
            vm = vm10;
            ++removed;
        }
        if (vm_trailing_zeros) {
            for (;;) {
                const uint64_t vm10 = vm / 10;
                const uint32_t vm_mod10 = (uint32_t)(vm - 10 * vm10);
                if (vm_mod10 != 0)
                    break;
                const uint64_t vp10 = vp / 10, vr10 = vr / 10;
                const uint32_t vr_mod10 = (uint32_t)(vr - 10 * vr10);
                vr_trailing_zeros &= last_removed == 0;
                last_removed = vr_mod10;
                vr = vr10;
                vp = vp10;
                vm = vm10;
                ++removed;
            }
        }
        if (vr_trailing_zeros && last_removed == 5 && vr % 2 == 0)
            last_removed = 4; /* exactly ...50...0: round to even */
        output = vr + ((vr == vm && (!accept_bounds || !vm_trailing_zeros)) || last_removed >= 5);
    } else {
        int round_up = 0;
        const uint64_t vp100 = vp / 100, vm100 = vm / 100;
        if (vp100 > vm100) {
            const uint64_t vr100 = vr / 100;
            const uint32_t vr_mod100 = (uint32_t)(vr - 100 * vr100);
            round_up = vr_mod100 >= 50;
            vr = vr100;
            vp = vp100;
            vm = vm100;
            removed += 2;
        }
        for (;;) {
            const uint64_t vp10 = vp / 10, vm10 = vm / 10;
            if (vp10 <= vm10)
                break;
            const uint64_t vr10 = vr / 10;
            const uint32_t vr_mod10 = (uint32_t)(vr - 10 * vr10);
            round_up = vr_mod10 >= 5;
            vr = vr10;
            vp = vp10;
            vm = vm10;
            ++removed;
        }
        output = vr + (vr == vm || round_up);
    }
    *digits = output;
    *exponent = e10 + removed;
}

/* repr(x) of a finite double into out (at most 24 bytes, no terminator); returns its length. */
static int repr_one(double x, char *out)
{
    uint64_t bits;
    memcpy(&bits, &x, sizeof bits);
    const int negative = (int)(bits >> 63);
    const uint64_t ieee_mantissa = bits & ((1ull << MANTISSA_BITS) - 1);
    const uint32_t ieee_exponent = (uint32_t)((bits >> MANTISSA_BITS) & ((1u << EXPONENT_BITS) - 1));
    int n = 0;
    if (negative)
        out[n++] = '-';
    if (ieee_exponent == 0 && ieee_mantissa == 0) {
        memcpy(out + n, "0.0", 3);
        return n + 3;
    }
    uint64_t digits;
    int32_t exponent;
    shortest(ieee_mantissa, ieee_exponent, &digits, &exponent);
    char d[20];
    int count = 0;
    while (digits != 0) { /* the digits, last first */
        d[count++] = (char)('0' + digits % 10);
        digits /= 10;
    }
    const int decpt = exponent + count; /* value = 0.d1d2... x 10^decpt */
    if (decpt <= -4 || decpt > 16) {
        out[n++] = d[count - 1];
        if (count > 1) {
            out[n++] = '.';
            for (int k = count - 2; k >= 0; --k)
                out[n++] = d[k];
        }
        int e = decpt - 1;
        out[n++] = 'e';
        out[n++] = e < 0 ? '-' : '+';
        if (e < 0)
            e = -e;
        if (e >= 100)
            out[n++] = (char)('0' + e / 100);
        out[n++] = (char)('0' + e / 10 % 10);
        out[n++] = (char)('0' + e % 10);
    } else if (decpt <= 0) {
        out[n++] = '0';
        out[n++] = '.';
        for (int k = 0; k < -decpt; ++k)
            out[n++] = '0';
        for (int k = count - 1; k >= 0; --k)
            out[n++] = d[k];
    } else if (decpt >= count) {
        for (int k = count - 1; k >= 0; --k)
            out[n++] = d[k];
        for (int k = count; k < decpt; ++k)
            out[n++] = '0';
        out[n++] = '.';
        out[n++] = '0';
    } else {
        for (int k = count - 1; k >= 0; --k) {
            out[n++] = d[k];
            if (count - 1 - k == decpt - 1)
                out[n++] = '.';
        }
    }
    return n;
}

/* The finite doubles of a sequence of floats, or -1 with a TypeError (not a float), or 0 (not finite). */
static int doubles(Py_ssize_t n, PyObject **items, double *values)
{
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (!PyFloat_Check(items[i])) {
            PyErr_Format(PyExc_TypeError, "log_core: item %zd is not a float", i);
            return -1;
        }
        const double x = PyFloat_AS_DOUBLE(items[i]);
        uint64_t bits;
        memcpy(&bits, &x, sizeof bits);
        if (((bits >> MANTISSA_BITS) & 0x7ff) == 0x7ff)
            return 0;
        values[i] = x;
    }
    return 1;
}

#define STACK_VALUES 64

/* join(floats) -> ",".join(map(float.__repr__, floats)), or None if one is not finite. */
static PyObject *join(PyObject *self, PyObject *arg)
{
    (void)self;
    if (!initialised) {
        PyErr_SetString(PyExc_RuntimeError, "log_core: init() first");
        return NULL;
    }
    PyObject *seq = PySequence_Fast(arg, "log_core.join: a sequence of floats");
    if (seq == NULL)
        return NULL;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    double stack_values[STACK_VALUES];
    char stack_text[STACK_VALUES * 25];
    double *values = n <= STACK_VALUES ? stack_values : PyMem_Malloc((size_t)n * sizeof(double));
    char *text = n <= STACK_VALUES ? stack_text : PyMem_Malloc((size_t)n * 25);
    PyObject *result = NULL;
    if (values == NULL || text == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const int ok = doubles(n, PySequence_Fast_ITEMS(seq), values);
    if (ok < 0)
        goto done;
    if (ok == 0) {
        result = Py_NewRef(Py_None);
        goto done;
    }
    Py_ssize_t length = 0;
    for (Py_ssize_t i = 0; i < n; ++i) {
        if (i > 0)
            text[length++] = ',';
        length += repr_one(values[i], text + length);
    }
    result = PyUnicode_DecodeASCII(text, length, NULL);
done:
    if (values != stack_values)
        PyMem_Free(values);
    if (text != stack_text)
        PyMem_Free(text);
    Py_DECREF(seq);
    return result;
}

/* texts(floats) -> tuple(map(float.__repr__, floats)), or None if one is not finite. */
static PyObject *texts(PyObject *self, PyObject *arg)
{
    (void)self;
    if (!initialised) {
        PyErr_SetString(PyExc_RuntimeError, "log_core: init() first");
        return NULL;
    }
    PyObject *seq = PySequence_Fast(arg, "log_core.texts: a sequence of floats");
    if (seq == NULL)
        return NULL;
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    double stack_values[STACK_VALUES];
    double *values = n <= STACK_VALUES ? stack_values : PyMem_Malloc((size_t)n * sizeof(double));
    PyObject *result = NULL;
    if (values == NULL) {
        PyErr_NoMemory();
        goto done;
    }
    const int ok = doubles(n, PySequence_Fast_ITEMS(seq), values);
    if (ok < 0)
        goto done;
    if (ok == 0) {
        result = Py_NewRef(Py_None);
        goto done;
    }
    result = PyTuple_New(n);
    if (result == NULL)
        goto done;
    for (Py_ssize_t i = 0; i < n; ++i) {
        char text[25];
        PyObject *item = PyUnicode_DecodeASCII(text, repr_one(values[i], text), NULL);
        if (item == NULL) {
            Py_CLEAR(result);
            goto done;
        }
        PyTuple_SET_ITEM(result, i, item);
    }
done:
    if (values != stack_values)
        PyMem_Free(values);
    Py_DECREF(seq);
    return result;
}

/* Python's x ** 2 for a finite x (CPython's float_pow: 0 for a zero, libm's pow of |x| else), or -1 where
 * Python would raise (an overflow) or flag a range error (a subnormal or zero square of a nonzero x: glibc
 * may set ERANGE, which CPython turns into OverflowError unless the result is 0): the caller then leaves the
 * transform to the Python code. Built with -fno-builtin: pow is the libm call, never folded into x * x. */
static double python_square(double x)
{
    if (x == 0.0)
        return 0.0;
    const double square = pow(fabs(x), 2.0);
    if (!(square >= DBL_MIN && square <= DBL_MAX))
        return -1.0;
    return square;
}

/* hil.log.schemas.quaternion's operations in its order (Shepperd's method; Python's max: the first of the
 * largest; max(v, 0.0) is v unless 0.0 > v). Returns 0 where the Python code would raise or give a
 * non-finite number (a zero or non-finite s or norm, a square out of range): the caller falls back to it. */
static int quaternion(const double m[12], double q[4])
{
    const double m00 = m[0], m01 = m[1], m02 = m[2], m10 = m[4], m11 = m[5], m12 = m[6];
    const double m20 = m[8], m21 = m[9], m22 = m[10];
    const double trace = m00 + m11 + m22;
    double largest = m00;
    if (m11 > largest)
        largest = m11;
    if (m22 > largest)
        largest = m22;
    double v, s, x, y, z, w;
    if (trace >= largest) {
        v = 1.0 + trace;
        if (0.0 > v)
            v = 0.0;
        s = 2.0 * sqrt(v);
        if (!(s != 0.0 && s <= DBL_MAX))
            return 0;
        x = (m21 - m12) / s, y = (m02 - m20) / s, z = (m10 - m01) / s, w = 0.25 * s;
    } else if (m00 >= m11 && m00 >= m22) {
        v = 1.0 + m00 - m11 - m22;
        if (0.0 > v)
            v = 0.0;
        s = 2.0 * sqrt(v);
        if (!(s != 0.0 && s <= DBL_MAX))
            return 0;
        x = 0.25 * s, y = (m01 + m10) / s, z = (m02 + m20) / s, w = (m21 - m12) / s;
    } else if (m11 >= m22) {
        v = 1.0 + m11 - m00 - m22;
        if (0.0 > v)
            v = 0.0;
        s = 2.0 * sqrt(v);
        if (!(s != 0.0 && s <= DBL_MAX))
            return 0;
        x = (m01 + m10) / s, y = 0.25 * s, z = (m12 + m21) / s, w = (m02 - m20) / s;
    } else {
        v = 1.0 + m22 - m00 - m11;
        if (0.0 > v)
            v = 0.0;
        s = 2.0 * sqrt(v);
        if (!(s != 0.0 && s <= DBL_MAX))
            return 0;
        x = (m02 + m20) / s, y = (m12 + m21) / s, z = 0.25 * s, w = (m10 - m01) / s;
    }
    if (w < 0.0)
        x = -x, y = -y, z = -z, w = -w;
    const double xx = python_square(x), yy = python_square(y), zz = python_square(z), ww = python_square(w);
    if (xx < 0.0 || yy < 0.0 || zz < 0.0 || ww < 0.0)
        return 0;
    const double n = sqrt(xx + yy + zz + ww);
    if (!(n != 0.0 && n <= DBL_MAX))
        return 0;
    q[0] = x / n, q[1] = y / n, q[2] = z / n, q[3] = w / n;
    return 1;
}

/* transform_texts(numbers) -> the texts of (x, y, z, qx, qy, qz, qw) of a transform's 12 numbers (R00 R01
 * R02 x R10 R11 R12 y R20 R21 R22 z, each a float), or None where hil.log.schemas' Python code must answer
 * (a number not a float or not finite, and the cases of quaternion above). */
static PyObject *transform_texts(PyObject *self, PyObject *arg)
{
    (void)self;
    if (!initialised) {
        PyErr_SetString(PyExc_RuntimeError, "log_core: init() first");
        return NULL;
    }
    PyObject *seq = PySequence_Fast(arg, "log_core.transform_texts: a sequence of 12 floats");
    if (seq == NULL)
        return NULL;
    double m[12], values[7];
    int ok = PySequence_Fast_GET_SIZE(seq) == 12;
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (int i = 0; ok && i < 12; ++i) {
        ok = PyFloat_Check(items[i]);
        if (ok) {
            m[i] = PyFloat_AS_DOUBLE(items[i]);
            ok = isfinite(m[i]);
        }
    }
    Py_DECREF(seq);
    if (!ok || !quaternion(m, values + 3))
        Py_RETURN_NONE;
    values[0] = m[3], values[1] = m[7], values[2] = m[11];
    for (int i = 3; i < 7; ++i)
        if (!isfinite(values[i]))
            Py_RETURN_NONE;
    PyObject *result = PyTuple_New(7);
    if (result == NULL)
        return NULL;
    for (int i = 0; i < 7; ++i) {
        char text[25];
        PyObject *item = PyUnicode_DecodeASCII(text, repr_one(values[i], text), NULL);
        if (item == NULL) {
            Py_DECREF(result);
            return NULL;
        }
        PyTuple_SET_ITEM(result, i, item);
    }
    return result;
}

/* init(inv, pos): the tables as bytes of native-endian uint64 (low, high) pairs, 342 and 326 of them. */
static PyObject *init(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer inv, pos;
    if (!PyArg_ParseTuple(args, "y*y*", &inv, &pos))
        return NULL;
    PyObject *result = NULL;
    if (inv.len != (Py_ssize_t)sizeof pow5_inv_split || pos.len != (Py_ssize_t)sizeof pow5_split) {
        PyErr_Format(PyExc_ValueError, "log_core.init: tables of %zd and %zd bytes expected",
                     (Py_ssize_t)sizeof pow5_inv_split, (Py_ssize_t)sizeof pow5_split);
    } else {
        memcpy(pow5_inv_split, inv.buf, sizeof pow5_inv_split);
        memcpy(pow5_split, pos.buf, sizeof pow5_split);
        initialised = 1;
        result = Py_NewRef(Py_None);
    }
    PyBuffer_Release(&inv);
    PyBuffer_Release(&pos);
    return result;
}

static PyMethodDef methods[] = {
    {"join", join, METH_O, "join(floats) -> ','.join(map(float.__repr__, floats)), or None if one is not finite"},
    {"texts", texts, METH_O, "texts(floats) -> tuple(map(float.__repr__, floats)), or None if one is not finite"},
    {"transform_texts", transform_texts, METH_O,
     "transform_texts(numbers) -> texts of (x, y, z, qx, qy, qz, qw) of a transform's 12 floats, or None"},
    {"init", init, METH_VARARGS, "init(inv, pos): Ryu's power-of-5 tables (hil.log.native computes them)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "log_core", NULL, -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_log_core(void) { return PyModule_Create(&module); }
