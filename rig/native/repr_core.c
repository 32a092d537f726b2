/* The shortest round-trip text of doubles, as Python's repr(float) writes it (hil.log.json_text).
 *
 * The digits are Ryu's (Ulf Adams, "Ryu: fast float-to-string conversion", PLDI 2018; the reference
 * implementation's d2s.c, Apache-2.0/Boost, restated here): the shortest decimal in the double's rounding
 * interval (its bounds included when the significand is even, as round-half-even parsing reads them), and of
 * those the closest to the double, ties to an even last digit: the digits CPython's repr takes from David
 * Gay's dtoa in mode 0. The layout is CPython's (Python/pystrtod.c, format_float_short, 'r' with
 * Py_DTSF_ADD_DOT_0): positional when the decimal point's position decpt (value = 0.d1d2... x 10^decpt)
 * is in -4 < decpt <= 16, with ".0" after an integer; else d.ddde+XX, at least two exponent digits.
 *
 * A CPython extension module (``repr_core``: texts, join, init), loaded by hil.log.native, not a ctypes
 * library as the rest of rig/native: a row of a message is a few numbers, and a ctypes call with its
 * conversions costs more than the reprs it saves. The power-of-5 tables (125-bit splits of 5^i and of
 * 2^k / 5^i) are computed exactly by the loader with Python integers and handed over once by init; the
 * loader checks the output against repr() on a sample before it uses it.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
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
            PyErr_Format(PyExc_TypeError, "repr_core: item %zd is not a float", i);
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
        PyErr_SetString(PyExc_RuntimeError, "repr_core: init() first");
        return NULL;
    }
    PyObject *seq = PySequence_Fast(arg, "repr_core.join: a sequence of floats");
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
        PyErr_SetString(PyExc_RuntimeError, "repr_core: init() first");
        return NULL;
    }
    PyObject *seq = PySequence_Fast(arg, "repr_core.texts: a sequence of floats");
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

/* init(inv, pos): the tables as bytes of native-endian uint64 (low, high) pairs, 342 and 326 of them. */
static PyObject *init(PyObject *self, PyObject *args)
{
    (void)self;
    Py_buffer inv, pos;
    if (!PyArg_ParseTuple(args, "y*y*", &inv, &pos))
        return NULL;
    PyObject *result = NULL;
    if (inv.len != (Py_ssize_t)sizeof pow5_inv_split || pos.len != (Py_ssize_t)sizeof pow5_split) {
        PyErr_Format(PyExc_ValueError, "repr_core.init: tables of %zd and %zd bytes expected",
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
    {"init", init, METH_VARARGS, "init(inv, pos): Ryu's power-of-5 tables (hil.log.native computes them)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "repr_core", NULL, -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit_repr_core(void) { return PyModule_Create(&module); }
