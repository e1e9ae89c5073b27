/*
 * Prepared C calls for the step loop: a CPython extension.
 *
 * ctypes spends about a microsecond per foreign call on argument conversion and
 * ffi set-up, more than a safety-filter step costs.  Each object here binds one
 * C function pointer, its fixed arguments and its buffers once, at build time,
 * and is called through the vectorcall protocol, so a call from the step loop
 * is one C call plus the conversion of the floats that actually change.
 *
 * Types (all callable):
 *   RealSetter(sig, fn, comp, vrs, on_error, keep)   obj(values)     -> None
 *   RealGetter(sig, fn, comp, vrs, on_error, keep)   obj(*ignored)   -> tuple of float
 *   TypedSetter(sig, type, fn, comp, vrs, n_values, names, on_error, keep)   obj(values) -> None
 *   TypedGetter(sig, type, fn, comp, vrs, n_values, names, on_error, keep)   obj(*ignored) -> tuple of float
 *   Stepper(sig, fn, comp, on_error, keep)           obj(t, h)       -> None
 *   Rk4(sig, fns, comp, x, n, on_error, keep[, events])  obj(t, h)   -> int flags (Model Exchange)
 *   IoCall(fn, io, n_io, n_in, out_off, n_out, keep) obj(values)     -> list of float
 *                                                    obj()           -> int (fn's return)
 *   BusProgram(bus, fns, ios, code, keep)           obj()           -> -1, or the failing call's tag
 *                                                    obj(h)          -> the same, h written first (advance)
 *
 * sig 2: fmi2SetReal / fmi2GetReal / fmi2DoStep; sig 3: fmi3SetFloat64 /
 * fmi3GetFloat64 / fmi3DoStep.  fn, comp and io are addresses (int).  When the
 * FMU returns a status above Warning, on_error(status, 0.0) is called (it is
 * expected to raise); fmi3DoStep's terminate / early-return flags call
 * on_error(-1, t_last) / on_error(-2, t_last), a Discard without them
 * on_error(2, t_last).  keep is held so the library and
 * buffers the addresses point into stay alive.
 *
 * Typed accessors carry the values of any FMI integer, Boolean or float type as
 * Python floats (exact: an integer beyond 2^53, a non-integral value for an
 * integer variable, a value out of its type's range or a Boolean other than 0 / 1
 * raises ValueError naming the variable; names holds one name per value).  type
 * is one of the T_* codes below; n_values counts array elements (FMI 3.0 nValues).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdbool.h>
#include <stdint.h>
#include <string.h>

typedef int (*rw2_t)(void *, const unsigned int *, size_t, void *);
typedef int (*rw3_t)(void *, const unsigned int *, size_t, void *, size_t);

/* value types of the typed accessors (FMI 3.0 names; T_INT2 / T_BOOL2: fmi2Integer / fmi2Boolean, both int) */
enum { T_F64, T_F32, T_I8, T_U8, T_I16, T_U16, T_I32, T_U32, T_I64, T_U64, T_BOOL3, T_INT2, T_BOOL2, T_COUNT };
static const size_t type_size[T_COUNT] = {8, 4, 1, 1, 2, 2, 4, 4, 8, 8, sizeof(bool), sizeof(int), sizeof(int)};
static const char *type_label[T_COUNT] = {"Float64", "Float32", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                                          "UInt32", "Int64", "UInt64", "Boolean", "Integer", "Boolean"};
#define EXACT_INT 9007199254740992.0 /* 2^53: every integer up to it is a double */
typedef int (*step2_t)(void *, double, double, int);
typedef int (*step3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*io_t)(double *);

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    int sig;
    void *fn;
    void *comp;
    Py_ssize_t n;       /* value references */
    unsigned int *vr;
    void *buf;          /* n_values values of the FMI type */
    int type;
    Py_ssize_t n_values;
    double *tmp;        /* typed setters: the values as doubles */
    PyObject *names;    /* typed: one variable name per value, for messages */
    PyObject *on_error;
    PyObject *keep;
} Accessor;

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    io_t fn;
    double *io;
    Py_ssize_t n_in, out_off, n_out;
    PyObject *keep;
} IoCall;

static void *address(PyObject *o, const char *what) {
    void *p = PyLong_AsVoidPtr(o);
    if (p == NULL && !PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "%s is a null address", what);
    return p;
}

/* Copy a sequence of n numbers into dst; a clear error on a wrong length or a non-number. */
static int read_floats(PyObject *values, double *dst, Py_ssize_t n) {
    PyObject *seq = PySequence_Fast(values, "values must be a sequence of numbers");
    if (seq == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != n) {
        PyErr_Format(PyExc_ValueError, "expected %zd values, got %zd", n, PySequence_Fast_GET_SIZE(seq));
        Py_DECREF(seq);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *it = items[i];
        double v = PyFloat_CheckExact(it) ? PyFloat_AS_DOUBLE(it) : PyFloat_AsDouble(it);
        if (v == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
        dst[i] = v;
    }
    Py_DECREF(seq);
    return 0;
}

static PyObject *to_list(const double *src, Py_ssize_t n) {
    PyObject *l = PyList_New(n);
    if (l == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *f = PyFloat_FromDouble(src[i]);
        if (f == NULL) {
            Py_DECREF(l);
            return NULL;
        }
        PyList_SET_ITEM(l, i, f);
    }
    return l;
}

static PyObject *to_tuple(const double *src, Py_ssize_t n) {
    PyObject *t = PyTuple_New(n);
    if (t == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *f = PyFloat_FromDouble(src[i]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

static PyObject *fail(PyObject *on_error, int code, double value) {
    PyObject *r = PyObject_CallFunction(on_error, "id", code, value);
    if (r == NULL) return NULL;
    Py_DECREF(r);
    Py_RETURN_NONE;  /* on_error chose not to raise */
}

/* ---- accessors ---------------------------------------------------------- */

static void accessor_dealloc(Accessor *self) {
    PyMem_Free(self->vr);
    PyMem_Free(self->buf);
    PyMem_Free(self->tmp);
    Py_XDECREF(self->names);
    Py_XDECREF(self->on_error);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int accessor_bind(Accessor *self, int sig, PyObject *fn, PyObject *comp, PyObject *on_error, PyObject *keep) {
    if (sig != 2 && sig != 3) {
        PyErr_Format(PyExc_ValueError, "sig must be 2 (FMI 2.0) or 3 (FMI 3.0), got %d", sig);
        return -1;
    }
    if (!PyCallable_Check(on_error)) {
        PyErr_SetString(PyExc_TypeError, "on_error must be callable");
        return -1;
    }
    self->sig = sig;
    if ((self->fn = address(fn, "fn")) == NULL) return -1;
    self->comp = PyLong_AsVoidPtr(comp);
    if (PyErr_Occurred()) return -1;
    Py_INCREF(on_error);
    Py_XSETREF(self->on_error, on_error);
    Py_INCREF(keep);
    Py_XSETREF(self->keep, keep);
    return 0;
}

static int accessor_setup(Accessor *self, int type, PyObject *vrs, Py_ssize_t n_values, PyObject *names) {
    if (type < 0 || type >= T_COUNT) {
        PyErr_Format(PyExc_ValueError, "unknown value type code %d", type);
        return -1;
    }
    if (type == T_INT2 || type == T_BOOL2 ? self->sig != 2 : (type != T_F64 && type != T_I32 && self->sig == 2)) {
        PyErr_Format(PyExc_ValueError, "value type %s does not exist in FMI %d.0", type_label[type], self->sig);
        return -1;
    }
    self->type = type;
    PyObject *seq = PySequence_Fast(vrs, "vrs must be a sequence of value references");
    if (seq == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n_values < 0) n_values = n;
    if (n_values < n || (self->sig == 2 && n_values != n)) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "%zd values for %zd value references", n_values, n);
        return -1;
    }
    if (names != Py_None && (!PyTuple_Check(names) || PyTuple_GET_SIZE(names) != n_values)) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "names must be a tuple of %zd names", n_values);
        return -1;
    }
    Py_INCREF(names);
    Py_XSETREF(self->names, names);
    PyMem_Free(self->vr);
    PyMem_Free(self->buf);
    PyMem_Free(self->tmp);
    self->tmp = NULL;
    self->vr = PyMem_Calloc(n ? n : 1, sizeof(unsigned int));
    self->buf = PyMem_Calloc(n_values ? n_values : 1, type_size[type] < 8 ? 8 : type_size[type]);
    if (type != T_F64) self->tmp = PyMem_Calloc(n_values ? n_values : 1, sizeof(double));
    if (self->vr == NULL || self->buf == NULL || (type != T_F64 && self->tmp == NULL)) {
        Py_DECREF(seq);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        unsigned long v = PyLong_AsUnsignedLong(PySequence_Fast_GET_ITEM(seq, i));
        if (v == (unsigned long)-1 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
        self->vr[i] = (unsigned int)v;
    }
    Py_DECREF(seq);
    self->n = n;
    self->n_values = n_values;
    return 0;
}

static int accessor_init_rw(Accessor *self, PyObject *args, PyObject *kw) {
    int sig;
    PyObject *fn, *comp, *vrs, *on_error, *keep;
    (void)kw;
    if (!PyArg_ParseTuple(args, "iOOOOO", &sig, &fn, &comp, &vrs, &on_error, &keep)) return -1;
    if (accessor_bind(self, sig, fn, comp, on_error, keep) < 0) return -1;
    return accessor_setup(self, T_F64, vrs, -1, Py_None);
}

static int accessor_init_typed(Accessor *self, PyObject *args, PyObject *kw) {
    int sig, type;
    Py_ssize_t n_values;
    PyObject *fn, *comp, *vrs, *names, *on_error, *keep;
    (void)kw;
    if (!PyArg_ParseTuple(args, "iiOOOnOOO", &sig, &type, &fn, &comp, &vrs, &n_values, &names, &on_error, &keep))
        return -1;
    if (accessor_bind(self, sig, fn, comp, on_error, keep) < 0) return -1;
    return accessor_setup(self, type, vrs, n_values, names);
}

/* ValueError naming the variable; text is the offending value, already formatted */
static PyObject *value_error(Accessor *self, Py_ssize_t i, const char *text, const char *why) {
    PyObject *name = self->names != NULL && self->names != Py_None ? PyTuple_GET_ITEM(self->names, i) : NULL;
    if (name != NULL)
        PyErr_Format(PyExc_ValueError, "%s variable %R: %s %s", type_label[self->type], name, text, why);
    else
        PyErr_Format(PyExc_ValueError, "%s value %zd: %s %s", type_label[self->type], i, text, why);
    return NULL;
}

static PyObject *float_error(Accessor *self, Py_ssize_t i, double v, const char *why) {
    char text[40];
    PyOS_snprintf(text, sizeof(text), "%.17g", v);
    return value_error(self, i, text, why);
}

/* the doubles in tmp into buf as the FMI type, checked exact */
static int to_typed(Accessor *self) {
    static const double lo[T_COUNT] = {0, 0, -128.0, 0, -32768.0, 0, -2147483648.0, 0, -9223372036854775808.0, 0,
                                       0, -2147483648.0, 0};
    static const double hi[T_COUNT] = {0, 0, 127.0, 255.0, 32767.0, 65535.0, 2147483647.0, 4294967295.0,
                                       9223372036854775807.0, 18446744073709551615.0, 1, 2147483647.0, 1};
    const double *v = self->tmp;
    for (Py_ssize_t i = 0; i < self->n_values; ++i) {
        double x = v[i];
        int t = self->type;
        if (t == T_F32) {
            float f = (float)x;
            if ((double)f != x && x == x) {
                float_error(self, i, x, "is not exactly representable as a Float32 (insert a conversion block)");
                return -1;
            }
            ((float *)self->buf)[i] = f;
            continue;
        }
        if (t == T_BOOL3 || t == T_BOOL2) {
            if (x != 0.0 && x != 1.0) {
                float_error(self, i, x, "is not a Boolean (0 or 1)");
                return -1;
            }
            if (t == T_BOOL3) ((bool *)self->buf)[i] = x != 0.0;
            else ((int *)self->buf)[i] = x != 0.0;
            continue;
        }
        /* integers: in range (the bounds of Int64 / UInt64 as doubles are 2^63 and 2^64, excluded) and integral
           (every double from 2^53 on is an integer) */
        int in_range = t == T_I64   ? (x >= lo[t] && x < 9223372036854775808.0)
                       : t == T_U64 ? (x >= 0.0 && x < 18446744073709551616.0)
                                    : (x >= lo[t] && x <= hi[t]);
        if (!in_range || (x < 9223372036854775808.0 && x != (double)(int64_t)x)) {
            float_error(self, i, x, "is not an integer in the range of the type (insert a conversion block)");
            return -1;
        }
        switch (t) {
            case T_I8: ((int8_t *)self->buf)[i] = (int8_t)x; break;
            case T_U8: ((uint8_t *)self->buf)[i] = (uint8_t)x; break;
            case T_I16: ((int16_t *)self->buf)[i] = (int16_t)x; break;
            case T_U16: ((uint16_t *)self->buf)[i] = (uint16_t)x; break;
            case T_I32: case T_INT2: ((int32_t *)self->buf)[i] = (int32_t)x; break;
            case T_U32: ((uint32_t *)self->buf)[i] = (uint32_t)x; break;
            case T_I64: ((int64_t *)self->buf)[i] = (int64_t)x; break;
            default: ((uint64_t *)self->buf)[i] = (uint64_t)x; break;
        }
    }
    return 0;
}

/* buf (the FMI type) as a tuple of floats; an integer beyond 2^53 is an error */
static PyObject *from_typed(Accessor *self) {
    Py_ssize_t n = self->n_values;
    PyObject *out = PyTuple_New(n);
    if (out == NULL) return NULL;
    for (Py_ssize_t i = 0; i < n; ++i) {
        double x;
        switch (self->type) {
            case T_F64: x = ((double *)self->buf)[i]; break;
            case T_F32: x = ((float *)self->buf)[i]; break;
            case T_I8: x = ((int8_t *)self->buf)[i]; break;
            case T_U8: x = ((uint8_t *)self->buf)[i]; break;
            case T_I16: x = ((int16_t *)self->buf)[i]; break;
            case T_U16: x = ((uint16_t *)self->buf)[i]; break;
            case T_I32: case T_INT2: x = ((int32_t *)self->buf)[i]; break;
            case T_U32: x = ((uint32_t *)self->buf)[i]; break;
            case T_BOOL3: x = ((bool *)self->buf)[i] ? 1.0 : 0.0; break;
            case T_BOOL2: x = ((int *)self->buf)[i] ? 1.0 : 0.0; break;
            case T_I64: {
                int64_t k = ((int64_t *)self->buf)[i];
                if (k > 9007199254740992LL || k < -9007199254740992LL) {
                    char text[32];
                    Py_DECREF(out);
                    PyOS_snprintf(text, sizeof(text), "%lld", (long long)k);
                    return value_error(self, i, text, "is beyond 2^53: not exact on the float64 signal bus");
                }
                x = (double)k;
                break;
            }
            default: {
                uint64_t k = ((uint64_t *)self->buf)[i];
                if (k > 9007199254740992ULL) {
                    char text[32];
                    Py_DECREF(out);
                    PyOS_snprintf(text, sizeof(text), "%llu", (unsigned long long)k);
                    return value_error(self, i, text, "is beyond 2^53: not exact on the float64 signal bus");
                }
                x = (double)k;
                break;
            }
        }
        PyObject *f = PyFloat_FromDouble(x);
        if (f == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, i, f);
    }
    return out;
}

static PyObject *setter_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Accessor *self = (Accessor *)obj;
    if (PyVectorcall_NARGS(nargsf) != 1 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "setter takes one sequence of values");
        return NULL;
    }
    if (self->type == T_F64) {
        if (read_floats(args[0], (double *)self->buf, self->n_values) < 0) return NULL;
    } else if (read_floats(args[0], self->tmp, self->n_values) < 0 || to_typed(self) < 0) {
        return NULL;
    }
    int s = self->sig == 2 ? ((rw2_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf)
                           : ((rw3_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf,
                                               (size_t)self->n_values);
    if (s > 1) return fail(self->on_error, s, 0.0);
    Py_RETURN_NONE;
}

static PyObject *getter_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Accessor *self = (Accessor *)obj;
    (void)args; (void)nargsf; (void)kwnames;  /* the master passes the time; a CS output ignores it */
    int s = self->sig == 2 ? ((rw2_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf)
                           : ((rw3_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf,
                                               (size_t)self->n_values);
    if (s > 1) return fail(self->on_error, s, 0.0);
    if (self->type == T_F64) return to_tuple((const double *)self->buf, self->n_values);
    return from_typed(self);
}

static int stepper_init(Accessor *self, PyObject *args, PyObject *kw) {
    int sig;
    PyObject *fn, *comp, *on_error, *keep;
    (void)kw;
    if (!PyArg_ParseTuple(args, "iOOOO", &sig, &fn, &comp, &on_error, &keep)) return -1;
    return accessor_bind(self, sig, fn, comp, on_error, keep);
}

static PyObject *stepper_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Accessor *self = (Accessor *)obj;
    if (PyVectorcall_NARGS(nargsf) != 2 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "stepper takes (t, h)");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), h;
    if (t == -1.0 && PyErr_Occurred()) return NULL;
    h = PyFloat_AsDouble(args[1]);
    if (h == -1.0 && PyErr_Occurred()) return NULL;
    if (self->sig == 2) {
        int s = ((step2_t)self->fn)(self->comp, t, h, 1);
        if (s > 1) return fail(self->on_error, s, 0.0);
    } else {
        bool event = false, terminate = false, early = false;
        double last = t;
        int s = ((step3_t)self->fn)(self->comp, t, h, true, &event, &terminate, &early, &last);
        if (s > 2) return fail(self->on_error, s, 0.0);
        if (terminate) return fail(self->on_error, -1, last);
        if (s == 2) return fail(self->on_error, 2, last);
        if (early) return fail(self->on_error, -2, last);
    }
    Py_RETURN_NONE;
}

static PyObject *accessor_size(Accessor *self, void *closure) {
    (void)closure;
    return PyLong_FromSsize_t(self->n_values);
}

static PyGetSetDef accessor_getset[] = {
    {"size", (getter)accessor_size, NULL, "number of values per call", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

#define ACCESSOR_TYPE(NAME, DOC, INIT, CALL)                                         \
    static PyObject *NAME##_new(PyTypeObject *type, PyObject *args, PyObject *kw) {  \
        Accessor *self = (Accessor *)type->tp_alloc(type, 0);                        \
        (void)args; (void)kw;                                                        \
        if (self != NULL) self->vectorcall = CALL;                                   \
        return (PyObject *)self;                                                     \
    }                                                                                \
    static PyTypeObject NAME##_Type = {                                              \
        PyVarObject_HEAD_INIT(NULL, 0)                                               \
        .tp_name = "testbed_fastcall." #NAME,                                        \
        .tp_basicsize = sizeof(Accessor),                                            \
        .tp_dealloc = (destructor)accessor_dealloc,                                  \
        .tp_vectorcall_offset = offsetof(Accessor, vectorcall),                      \
        .tp_call = PyVectorcall_Call,                                                \
        .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_VECTORCALL,                  \
        .tp_doc = DOC,                                                               \
        .tp_getset = accessor_getset,                                                \
        .tp_init = (initproc)INIT,                                                   \
        .tp_new = NAME##_new,                                                        \
    };

ACCESSOR_TYPE(RealSetter, "Prepared fmi2SetReal / fmi3SetFloat64: obj(values).", accessor_init_rw, setter_call)
ACCESSOR_TYPE(RealGetter, "Prepared fmi2GetReal / fmi3GetFloat64: obj() -> tuple.", accessor_init_rw, getter_call)
ACCESSOR_TYPE(Stepper, "Prepared fmi2DoStep / fmi3DoStep: obj(t, h).", stepper_init, stepper_call)
ACCESSOR_TYPE(TypedSetter, "Prepared typed set of FMI variables (values as floats): obj(values).",
              accessor_init_typed, setter_call)
ACCESSOR_TYPE(TypedGetter, "Prepared typed get of FMI variables: obj() -> tuple of float.", accessor_init_typed,
              getter_call)

/* ---- Model Exchange: one classical RK4 step, inputs held ------------------ */

typedef int (*settime_t)(void *, double);
typedef int (*setx_t)(void *, const double *, size_t);
typedef int (*getdx_t)(void *, double *, size_t);
typedef int (*done2_t)(void *, int, int *, int *);
typedef int (*done3_t)(void *, bool, bool *, bool *);

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    int sig;
    settime_t set_time;
    setx_t set_x;
    getdx_t get_dx;
    void *completed;
    void *comp;
    double *x;   /* the block's state buffer: set_state/get_state see the same values */
    Py_ssize_t n;
    double *work; /* xs, k1..k4 */
    /* event indicators (nz > 0): the step keeps x and k1 at its start in start[0:n], start[n:2n], reads
       the indicators after it into z and compares their domains (z > 0 or z <= 0) with z_prev */
    getdx_t get_z;
    double *z, *z_prev, *start;
    Py_ssize_t nz;
    PyObject *on_error;
    PyObject *keep;
} Rk4;

/* flags returned by a step */
#define RK4_STATE_EVENT 1 /* an indicator changed its domain: completedIntegratorStep was not called */
#define RK4_STEP_EVENT 2  /* completedIntegratorStep asked for event mode */
#define RK4_TERMINATE 4   /* completedIntegratorStep asked to terminate */

static void rk4_dealloc(Rk4 *self) {
    PyMem_Free(self->work);
    Py_XDECREF(self->on_error);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* on_error(status, k): k names the call (0 SetTime, 1 SetContinuousStates, 2 GetDerivatives,
   3 CompletedIntegratorStep, 4 GetEventIndicators) */
#define RK4_CALL(expr, k) do { int s_ = (expr); if (s_ > 1) return fail(self->on_error, s_, (k)); } while (0)

static PyObject *rk4_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Rk4 *self = (Rk4 *)obj;
    if (PyVectorcall_NARGS(nargsf) != 2 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "the RK4 step takes (t, h)");
        return NULL;
    }
    double t = PyFloat_AsDouble(args[0]), h;
    if (t == -1.0 && PyErr_Occurred()) return NULL;
    h = PyFloat_AsDouble(args[1]);
    if (h == -1.0 && PyErr_Occurred()) return NULL;
    const Py_ssize_t n = self->n;
    const size_t nn = (size_t)n;
    double *x = self->x, *xs = self->work, *k1 = xs + n, *k2 = k1 + n, *k3 = k2 + n, *k4 = k3 + n;
    void *c = self->comp;
    Py_ssize_t i;
    int flags = 0;
    /* the inputs may have changed since the last step; (x, t) was last set here.  Without continuous
       states only the time moves (fmi2SetContinuousStates with nx = 0 is not called). */
    if (n == 0) {
        RK4_CALL(self->set_time(c, t + h), 0);
    } else {
        RK4_CALL(self->set_time(c, t), 0);
        RK4_CALL(self->set_x(c, x, nn), 1);
        RK4_CALL(self->get_dx(c, k1, nn), 2);
        if (self->nz > 0) {
            memcpy(self->start, x, nn * sizeof(double));
            memcpy(self->start + n, k1, nn * sizeof(double));
        }
        for (i = 0; i < n; ++i) xs[i] = x[i] + 0.5 * h * k1[i];
        RK4_CALL(self->set_time(c, t + 0.5 * h), 0);
        RK4_CALL(self->set_x(c, xs, nn), 1);
        RK4_CALL(self->get_dx(c, k2, nn), 2);
        for (i = 0; i < n; ++i) xs[i] = x[i] + 0.5 * h * k2[i];
        RK4_CALL(self->set_x(c, xs, nn), 1);
        RK4_CALL(self->get_dx(c, k3, nn), 2);
        for (i = 0; i < n; ++i) xs[i] = x[i] + h * k3[i];
        RK4_CALL(self->set_time(c, t + h), 0);
        RK4_CALL(self->set_x(c, xs, nn), 1);
        RK4_CALL(self->get_dx(c, k4, nn), 2);
        for (i = 0; i < n; ++i) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        RK4_CALL(self->set_x(c, x, nn), 1);
    }
    if (self->nz > 0) {
        const Py_ssize_t nz = self->nz;
        RK4_CALL(self->get_z(c, self->z, (size_t)nz), 4);
        for (i = 0; i < nz; ++i)
            if ((self->z[i] > 0.0) != (self->z_prev[i] > 0.0)) return PyLong_FromLong(RK4_STATE_EVENT);
        memcpy(self->z_prev, self->z, (size_t)nz * sizeof(double));
    }
    if (self->sig == 2) {
        int event = 0, terminate = 0;
        RK4_CALL(((done2_t)self->completed)(c, 1, &event, &terminate), 3);
        flags = (event ? RK4_STEP_EVENT : 0) | (terminate ? RK4_TERMINATE : 0);
    } else {
        bool event = false, terminate = false;
        RK4_CALL(((done3_t)self->completed)(c, true, &event, &terminate), 3);
        flags = (event ? RK4_STEP_EVENT : 0) | (terminate ? RK4_TERMINATE : 0);
    }
    return PyLong_FromLong(flags);
}

static PyObject *rk4_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    (void)args; (void)kw;
    Rk4 *self = (Rk4 *)type->tp_alloc(type, 0);
    if (self != NULL) self->vectorcall = rk4_call;
    return (PyObject *)self;
}

static int rk4_init(Rk4 *self, PyObject *args, PyObject *kw) {
    PyObject *fns, *comp, *x, *on_error, *keep, *events = Py_None;
    (void)kw;
    if (!PyArg_ParseTuple(args, "iOOOnOO|O", &self->sig, &fns, &comp, &x, &self->n, &on_error, &keep, &events))
        return -1;
    if (self->sig != 2 && self->sig != 3) {
        PyErr_Format(PyExc_ValueError, "sig must be 2 (FMI 2.0) or 3 (FMI 3.0), got %d", self->sig);
        return -1;
    }
    if (!PyTuple_Check(fns) || PyTuple_GET_SIZE(fns) != 4) {
        PyErr_SetString(PyExc_TypeError, "fns must be a tuple (set_time, set_x, get_dx, completed) of addresses");
        return -1;
    }
    if (self->n < 0) {
        PyErr_SetString(PyExc_ValueError, "the number of states must be >= 0");
        return -1;
    }
    self->nz = 0;
    if (events != Py_None) {
        /* (get_z, z, z_prev, start, nz): addresses of fmi2/3GetEventIndicators and of three double buffers */
        PyObject *gz, *za, *zp, *st;
        if (!PyArg_ParseTuple(events, "OOOOn", &gz, &za, &zp, &st, &self->nz)) return -1;
        if (self->nz < 0) {
            PyErr_SetString(PyExc_ValueError, "the number of event indicators must be >= 0");
            return -1;
        }
        if (self->nz > 0) {
            if ((self->get_z = (getdx_t)address(gz, "get_z")) == NULL) return -1;
            if ((self->z = (double *)address(za, "z")) == NULL) return -1;
            if ((self->z_prev = (double *)address(zp, "z_prev")) == NULL) return -1;
            if ((self->start = (double *)address(st, "start")) == NULL) return -1;
        }
    }
    void *f[4];
    for (int i = 0; i < 4; ++i)
        if ((f[i] = address(PyTuple_GET_ITEM(fns, i), "a function")) == NULL) return -1;
    self->set_time = (settime_t)f[0];
    self->set_x = (setx_t)f[1];
    self->get_dx = (getdx_t)f[2];
    self->completed = f[3];
    self->comp = PyLong_AsVoidPtr(comp);
    if (PyErr_Occurred()) return -1;
    if (self->n > 0 && (self->x = (double *)address(x, "x")) == NULL) return -1;
    if (!PyCallable_Check(on_error)) {
        PyErr_SetString(PyExc_TypeError, "on_error must be callable");
        return -1;
    }
    PyMem_Free(self->work);
    if ((self->work = PyMem_Calloc((size_t)(5 * self->n + 1), sizeof(double))) == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    Py_INCREF(on_error);
    Py_XSETREF(self->on_error, on_error);
    Py_INCREF(keep);
    Py_XSETREF(self->keep, keep);
    return 0;
}

static PyTypeObject Rk4_Type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "testbed_fastcall.Rk4",
    .tp_basicsize = sizeof(Rk4),
    .tp_dealloc = (destructor)rk4_dealloc,
    .tp_vectorcall_offset = offsetof(Rk4, vectorcall),
    .tp_call = PyVectorcall_Call,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "One classical RK4 step of a Model Exchange FMU with its inputs held: obj(t, h) -> event flags.",
    .tp_init = (initproc)rk4_init,
    .tp_new = rk4_new,
};

/* ---- one call of a generated step on its io buffer ------------------------ */

static void io_dealloc(IoCall *self) {
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *io_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    IoCall *self = (IoCall *)obj;
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    if (nargs > 1 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "the step takes one sequence of inputs, or nothing");
        return NULL;
    }
    if (nargs == 1 && read_floats(args[0], self->io, self->n_in) < 0) return NULL;
    int r = self->fn(self->io);
    if (nargs == 0) return PyLong_FromLong(r);
    return to_list(self->io + self->out_off, self->n_out);
}

static PyObject *io_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    (void)args; (void)kw;
    IoCall *self = (IoCall *)type->tp_alloc(type, 0);
    if (self != NULL) self->vectorcall = io_call;
    return (PyObject *)self;
}

static int io_init(IoCall *self, PyObject *args, PyObject *kw) {
    PyObject *fn, *io, *keep;
    Py_ssize_t n_io;
    (void)kw;
    if (!PyArg_ParseTuple(args, "OOnnnnO", &fn, &io, &n_io, &self->n_in, &self->out_off, &self->n_out, &keep))
        return -1;
    if (self->n_in < 0 || self->n_out < 0 || self->out_off < self->n_in || self->out_off + self->n_out > n_io) {
        PyErr_Format(PyExc_ValueError, "inputs [0, %zd) and outputs [%zd, %zd) do not fit a buffer of %zd",
                     self->n_in, self->out_off, self->out_off + self->n_out, n_io);
        return -1;
    }
    if ((self->fn = (io_t)address(fn, "fn")) == NULL) return -1;
    if ((self->io = (double *)address(io, "io")) == NULL) return -1;
    Py_INCREF(keep);
    Py_XSETREF(self->keep, keep);
    return 0;
}

static PyTypeObject IoCall_Type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "testbed_fastcall.IoCall",
    .tp_basicsize = sizeof(IoCall),
    .tp_dealloc = (destructor)io_dealloc,
    .tp_vectorcall_offset = offsetof(IoCall, vectorcall),
    .tp_call = PyVectorcall_Call,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "int fn(double* io) on a bound buffer: obj(inputs) writes io[0:n_in], calls, returns the outputs; obj() only calls.",
    .tp_init = (initproc)io_init,
    .tp_new = io_new,
};

/* ---- a run of C-form blocks on the master's bus --------------------------- */

/* A program of four-integer instructions over the master's bus (a Python list of floats) and the io buffers of
 * C-form blocks, run in one call instead of one Python operation per connection:
 *   P_SET  io off slot  ->  ios[io][off] = bus[slot]
 *   P_GET  io off slot  ->  bus[slot] = ios[io][off]
 *   P_CALL fn io tag    ->  rc = fns[fn](ios[io]); rc != 0 ends the program and returns tag
 *   P_STEP fn io hoff   ->  ios[io][hoff] = h; the same call and check, the tag in the next instruction's last slot
 * The bus never changes length during a run (the master assigns slices of equal length); its length is checked
 * against the largest slot on every call all the same, since a shorter list would be written out of bounds. */
enum { P_SET, P_GET, P_CALL, P_STEP };

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    PyObject *bus;
    Py_ssize_t n_code, max_slot, n_fns, n_ios;
    long long *code;
    io_t *fns;
    double **ios;
    PyObject *keep;
} BusProgram;

static void bp_dealloc(BusProgram *self) {
    Py_XDECREF(self->bus);
    Py_XDECREF(self->keep);
    PyMem_Free(self->code);
    PyMem_Free(self->fns);
    PyMem_Free(self->ios);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *bp_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    BusProgram *self = (BusProgram *)obj;
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    double h = 0.0;
    if (nargs > 1 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "a bus program takes the step h or nothing");
        return NULL;
    }
    if (nargs == 1) {
        h = PyFloat_AsDouble(args[0]);
        if (h == -1.0 && PyErr_Occurred()) return NULL;
    }
    PyObject *bus = self->bus;
    if (PyList_GET_SIZE(bus) <= self->max_slot) {
        PyErr_Format(PyExc_RuntimeError, "the bus has %zd values, the program addresses slot %zd",
                     PyList_GET_SIZE(bus), self->max_slot);
        return NULL;
    }
    PyObject **items = ((PyListObject *)bus)->ob_item;
    const long long *c = self->code, *end = self->code + 4 * self->n_code;
    for (; c < end; c += 4) {
        switch (c[0]) {
        case P_SET: {
            PyObject *it = items[c[3]];
            double v = PyFloat_CheckExact(it) ? PyFloat_AS_DOUBLE(it) : PyFloat_AsDouble(it);
            if (v == -1.0 && PyErr_Occurred()) return NULL;
            self->ios[c[1]][c[2]] = v;
            break;
        }
        case P_GET: {
            PyObject *f = PyFloat_FromDouble(self->ios[c[1]][c[2]]);
            if (f == NULL) return NULL;
            PyObject *old = items[c[3]];
            items[c[3]] = f;
            Py_DECREF(old);
            break;
        }
        case P_CALL:
            if (self->fns[c[1]](self->ios[c[2]]) != 0) return PyLong_FromLongLong(c[3]);
            break;
        case P_STEP:
            self->ios[c[2]][c[3]] = h;
            if (self->fns[c[1]](self->ios[c[2]]) != 0) return PyLong_FromLongLong(c[7]);
            c += 4; /* the tag instruction */
            break;
        }
    }
    return PyLong_FromLong(-1);
}

static PyObject *bp_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    (void)args; (void)kw;
    BusProgram *self = (BusProgram *)type->tp_alloc(type, 0);
    if (self != NULL) self->vectorcall = bp_call;
    return (PyObject *)self;
}

static int read_addresses(PyObject *seq_in, void ***dst, Py_ssize_t *n, const char *what) {
    PyObject *seq = PySequence_Fast(seq_in, "expected a sequence of addresses");
    if (seq == NULL) return -1;
    *n = PySequence_Fast_GET_SIZE(seq);
    *dst = PyMem_Calloc(*n ? *n : 1, sizeof(void *));
    if (*dst == NULL) {
        Py_DECREF(seq);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < *n; ++i) {
        if (((*dst)[i] = address(PySequence_Fast_GET_ITEM(seq, i), what)) == NULL) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

static int bp_init(BusProgram *self, PyObject *args, PyObject *kw) {
    PyObject *bus, *fns, *ios, *code, *keep;
    (void)kw;
    if (!PyArg_ParseTuple(args, "O!OOOO", &PyList_Type, &bus, &fns, &ios, &code, &keep)) return -1;
    if (read_addresses(fns, (void ***)&self->fns, &self->n_fns, "fn") < 0) return -1;
    if (read_addresses(ios, (void ***)&self->ios, &self->n_ios, "io") < 0) return -1;
    PyObject *seq = PySequence_Fast(code, "code must be a sequence of integers");
    if (seq == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    if (n % 4 != 0) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "code has %zd integers, not a multiple of 4", n);
        return -1;
    }
    self->n_code = n / 4;
    self->code = PyMem_Calloc(n ? n : 1, sizeof(long long));
    if (self->code == NULL) {
        Py_DECREF(seq);
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; ++i) {
        self->code[i] = PyLong_AsLongLong(PySequence_Fast_GET_ITEM(seq, i));
        if (self->code[i] == -1 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    self->max_slot = -1;
    for (Py_ssize_t k = 0; k < self->n_code; ++k) {
        long long *c = self->code + 4 * k;
        int bad;
        switch (c[0]) {
        case P_SET: case P_GET:
            bad = c[1] < 0 || c[1] >= self->n_ios || c[2] < 0 || c[3] < 0;
            if (c[3] > self->max_slot) self->max_slot = c[3];
            break;
        case P_CALL:
            bad = c[1] < 0 || c[1] >= self->n_fns || c[2] < 0 || c[2] >= self->n_ios;
            break;
        case P_STEP:
            bad = c[1] < 0 || c[1] >= self->n_fns || c[2] < 0 || c[2] >= self->n_ios || c[3] < 0
                  || k + 1 >= self->n_code;
            ++k; /* its tag */
            break;
        default:
            bad = 1;
        }
        if (bad) {
            PyErr_Format(PyExc_ValueError, "instruction %zd (%lld %lld %lld %lld) is not valid", k, c[0], c[1],
                         c[2], c[3]);
            return -1;
        }
    }
    Py_INCREF(bus);
    Py_XSETREF(self->bus, bus);
    Py_INCREF(keep);
    Py_XSETREF(self->keep, keep);
    return 0;
}

static PyTypeObject BusProgram_Type = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "testbed_fastcall.BusProgram",
    .tp_basicsize = sizeof(BusProgram),
    .tp_dealloc = (destructor)bp_dealloc,
    .tp_vectorcall_offset = offsetof(BusProgram, vectorcall),
    .tp_call = PyVectorcall_Call,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_doc = "Copies between the master's bus and C-form buffers and calls of their steps: obj() or obj(h) -> "
              "-1, or the tag of the call that failed.",
    .tp_init = (initproc)bp_init,
    .tp_new = bp_new,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "testbed_fastcall", "Prepared C calls for the step loop.", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_testbed_fastcall(void) {
    PyTypeObject *types[] = {&RealSetter_Type, &RealGetter_Type, &TypedSetter_Type, &TypedGetter_Type,
                             &Stepper_Type, &Rk4_Type, &IoCall_Type, &BusProgram_Type};
    const char *names[] = {"RealSetter", "RealGetter", "TypedSetter", "TypedGetter", "Stepper", "Rk4", "IoCall", "BusProgram"};
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    for (int i = 0; i < 8; ++i) {
        if (PyType_Ready(types[i]) < 0 || PyModule_AddObjectRef(m, names[i], (PyObject *)types[i]) < 0) {
            Py_DECREF(m);
            return NULL;
        }
    }
    return m;
}
