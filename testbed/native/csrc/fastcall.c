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
 *   Stepper(sig, fn, comp, on_error, keep)           obj(t, h)       -> None
 *   Rk4(sig, fns, comp, x, n, on_error, keep)        obj(t, h)       -> None  (Model Exchange)
 *   IoCall(fn, io, n_io, n_in, out_off, n_out, keep) obj(values)     -> list of float
 *                                                    obj()           -> int (fn's return)
 *
 * sig 2: fmi2SetReal / fmi2GetReal / fmi2DoStep; sig 3: fmi3SetFloat64 /
 * fmi3GetFloat64 / fmi3DoStep.  fn, comp and io are addresses (int).  When the
 * FMU returns a status above Warning, on_error(status, 0.0) is called (it is
 * expected to raise); fmi3DoStep's terminate / early-return flags call
 * on_error(-1, t_last) / on_error(-2, t_last).  keep is held so the library and
 * buffers the addresses point into stay alive.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdbool.h>
#include <string.h>

typedef int (*rw2_t)(void *, const unsigned int *, size_t, double *);
typedef int (*rw3_t)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*step2_t)(void *, double, double, int);
typedef int (*step3_t)(void *, double, double, bool, bool *, bool *, bool *, double *);
typedef int (*io_t)(double *);

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    int sig;
    void *fn;
    void *comp;
    Py_ssize_t n;
    unsigned int *vr;
    double *buf;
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

static int accessor_init_rw(Accessor *self, PyObject *args, PyObject *kw) {
    int sig;
    PyObject *fn, *comp, *vrs, *on_error, *keep;
    (void)kw;
    if (!PyArg_ParseTuple(args, "iOOOOO", &sig, &fn, &comp, &vrs, &on_error, &keep)) return -1;
    if (accessor_bind(self, sig, fn, comp, on_error, keep) < 0) return -1;
    PyObject *seq = PySequence_Fast(vrs, "vrs must be a sequence of value references");
    if (seq == NULL) return -1;
    Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    PyMem_Free(self->vr);
    PyMem_Free(self->buf);
    self->vr = PyMem_Calloc(n ? n : 1, sizeof(unsigned int));
    self->buf = PyMem_Calloc(n ? n : 1, sizeof(double));
    if (self->vr == NULL || self->buf == NULL) {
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
    return 0;
}

static PyObject *setter_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Accessor *self = (Accessor *)obj;
    if (PyVectorcall_NARGS(nargsf) != 1 || kwnames != NULL) {
        PyErr_SetString(PyExc_TypeError, "setter takes one sequence of values");
        return NULL;
    }
    if (read_floats(args[0], self->buf, self->n) < 0) return NULL;
    int s = self->sig == 2 ? ((rw2_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf)
                           : ((rw3_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf, (size_t)self->n);
    if (s > 1) return fail(self->on_error, s, 0.0);
    Py_RETURN_NONE;
}

static PyObject *getter_call(PyObject *obj, PyObject *const *args, size_t nargsf, PyObject *kwnames) {
    Accessor *self = (Accessor *)obj;
    (void)args; (void)nargsf; (void)kwnames;  /* the master passes the time; a CS output ignores it */
    int s = self->sig == 2 ? ((rw2_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf)
                           : ((rw3_t)self->fn)(self->comp, self->vr, (size_t)self->n, self->buf, (size_t)self->n);
    if (s > 1) return fail(self->on_error, s, 0.0);
    return to_tuple(self->buf, self->n);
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
        if (s > 1) return fail(self->on_error, s, 0.0);
        if (terminate) return fail(self->on_error, -1, last);
        if (early) return fail(self->on_error, -2, last);
    }
    Py_RETURN_NONE;
}

static PyObject *accessor_size(Accessor *self, void *closure) {
    (void)closure;
    return PyLong_FromSsize_t(self->n);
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
    PyObject *on_error;
    PyObject *keep;
} Rk4;

static void rk4_dealloc(Rk4 *self) {
    PyMem_Free(self->work);
    Py_XDECREF(self->on_error);
    Py_XDECREF(self->keep);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* on_error(status, k): k names the call (0 SetTime, 1 SetContinuousStates, 2 GetDerivatives,
   3 CompletedIntegratorStep); status -3: the FMU asked for event mode or termination */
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
    /* the inputs may have changed since the last step; (x, t) was last set here */
    RK4_CALL(self->set_time(c, t), 0);
    RK4_CALL(self->set_x(c, x, nn), 1);
    RK4_CALL(self->get_dx(c, k1, nn), 2);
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
    if (self->sig == 2) {
        int event = 0, terminate = 0;
        RK4_CALL(((done2_t)self->completed)(c, 1, &event, &terminate), 3);
        if (event || terminate) return fail(self->on_error, -3, 3);
    } else {
        bool event = false, terminate = false;
        RK4_CALL(((done3_t)self->completed)(c, true, &event, &terminate), 3);
        if (event || terminate) return fail(self->on_error, -3, 3);
    }
    Py_RETURN_NONE;
}

static PyObject *rk4_new(PyTypeObject *type, PyObject *args, PyObject *kw) {
    (void)args; (void)kw;
    Rk4 *self = (Rk4 *)type->tp_alloc(type, 0);
    if (self != NULL) self->vectorcall = rk4_call;
    return (PyObject *)self;
}

static int rk4_init(Rk4 *self, PyObject *args, PyObject *kw) {
    PyObject *fns, *comp, *x, *on_error, *keep;
    (void)kw;
    if (!PyArg_ParseTuple(args, "iOOOnOO", &self->sig, &fns, &comp, &x, &self->n, &on_error, &keep)) return -1;
    if (self->sig != 2 && self->sig != 3) {
        PyErr_Format(PyExc_ValueError, "sig must be 2 (FMI 2.0) or 3 (FMI 3.0), got %d", self->sig);
        return -1;
    }
    if (!PyTuple_Check(fns) || PyTuple_GET_SIZE(fns) != 4) {
        PyErr_SetString(PyExc_TypeError, "fns must be a tuple (set_time, set_x, get_dx, completed) of addresses");
        return -1;
    }
    if (self->n < 1) {
        PyErr_SetString(PyExc_ValueError, "an RK4 step needs at least one state");
        return -1;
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
    if ((self->x = (double *)address(x, "x")) == NULL) return -1;
    if (!PyCallable_Check(on_error)) {
        PyErr_SetString(PyExc_TypeError, "on_error must be callable");
        return -1;
    }
    PyMem_Free(self->work);
    if ((self->work = PyMem_Calloc((size_t)(5 * self->n), sizeof(double))) == NULL) {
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
    .tp_doc = "One classical RK4 step of a Model Exchange FMU with its inputs held: obj(t, h).",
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

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "testbed_fastcall", "Prepared C calls for the step loop.", -1, NULL,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit_testbed_fastcall(void) {
    PyTypeObject *types[] = {&RealSetter_Type, &RealGetter_Type, &Stepper_Type, &Rk4_Type, &IoCall_Type};
    const char *names[] = {"RealSetter", "RealGetter", "Stepper", "Rk4", "IoCall"};
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) return NULL;
    for (int i = 0; i < 5; ++i) {
        if (PyType_Ready(types[i]) < 0 || PyModule_AddObjectRef(m, names[i], (PyObject *)types[i]) < 0) {
            Py_DECREF(m);
            return NULL;
        }
    }
    return m;
}
