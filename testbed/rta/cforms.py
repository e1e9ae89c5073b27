"""C forms of the blocks around the run-time assurance filters: the guided pilot, the F-16 inner loops, the traffic
data link and the separation monitor.

Each function returns the :class:`~testbed.native.cform.CForm` of one block, the same operations in the same order
as its Python ``outputs_at`` / ``update`` (compiled without fused multiply-adds), so both paths give the same
numbers to the last bit (tested).  With these, a collision-avoidance diagram is JSBSim plus C-form blocks only,
and the master steps every run of C-form blocks from C (:mod:`testbed.core.native_plan`).  The block parameters are
buffer parameters, not literals: blocks that differ only in their parameters share one compiled library.
"""

from __future__ import annotations

import math

from testbed.native.cform import TB_EXPORT_PREAMBLE, CForm, CVariable, c_double

_HELPERS = """
/* Python's min(a, b) and max(a, b): the first argument unless the second is strictly smaller / larger */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }
"""


def start_clock(blk, t0: float, h: float) -> None:
    """Reset the C engine of ``blk`` (a pilot or a link on its C form) and start its clock ``t0 + k h``.

    Every clocked form here keeps its start time two slots before ``h_offset`` and the steps taken ``k`` one
    before it; ``tbx_advance`` counts ``k``.

    Parameters
    ----------
    blk : GuidedPilotBlock or TrafficLinkBlock
        The block, on its C engine.
    t0 : float
        Start time [s].
    h : float
        The block's step [s].
    """
    blk._c_reset()
    k = blk._c_engine.form.h_offset
    blk._c_io[k - 2], blk._c_io[k - 1], blk._c_io[k] = t0, 0.0, h


def _vars(names, first: int, units=None, starts=None) -> list[CVariable]:
    units = units or [""] * len(names)
    starts = starts or [0.0] * len(names)
    return [CVariable(n, first + k, u, float(s)) for k, (n, u, s) in enumerate(zip(names, units, starts))]


# -- the guided pilot -------------------------------------------------------------------------------------------

_PILOT_PARAMS = ("heading", "altitude", "t_push", "gamma_push", "bank_push", "gamma_rate", "bank_max", "p_max",
                 "k_chi", "k_phi", "k_h", "gamma_lim", "k_gam", "k_c", "k_v", "n_rate", "p_rate", "n_lo", "n_hi", "n0",
                 "aware")

_PILOT_C = r"""
#define G_FT {g_ft}
#define NIN {nin}
#define PAR {par}
#define OUT {out}
#define ST {st}
#define H {h}
enum {{ HEADING, ALTITUDE, T_PUSH, GAMMA, BANK, RATE, BANK_MAX, P_MAX, K_CHI, K_PHI, K_H, GAMMA_LIM, K_GAM, K_C, K_V,
       N_RATE, P_RATE, N_LO, N_HI, N0, AWARE }};
/* state: the stick (command, rate of both channels), its next value, the altitude held, the filter seen acting,
   the hand-back (set, flight-path angle, heading), the start time and the number of steps taken */
enum {{ S_CN, S_VN, S_CP, S_VP, X_CN, X_VN, X_CP, X_VP, H0, SEEN, BACK, BACK_GAM, BACK_CHI, T0, K }};

static double wrap(double a) {{ return a - 2.0 * M_PI * floor((a + M_PI) / (2.0 * M_PI)); }}

static void shape(const double* p, double* d, double* v, double target, double rate, double h) {{
    double kc = p[K_C], kv = p[K_V], lo = -rate, c0 = *d, w0 = *v, e, a1, b1, a2, b2, a3, b3, a4, b4;
    a1 = w0;
    e = kc * (target - c0);
    b1 = kv * ((e < lo ? lo : (e > rate ? rate : e)) - a1);
    a2 = w0 + 0.5 * h * b1;
    e = kc * (target - (c0 + 0.5 * h * a1));
    b2 = kv * ((e < lo ? lo : (e > rate ? rate : e)) - a2);
    a3 = w0 + 0.5 * h * b2;
    e = kc * (target - (c0 + 0.5 * h * a2));
    b3 = kv * ((e < lo ? lo : (e > rate ? rate : e)) - a3);
    a4 = w0 + h * b3;
    e = kc * (target - (c0 + h * a3));
    b4 = kv * ((e < lo ? lo : (e > rate ? rate : e)) - a4);
    *d = c0 + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4);
    *v = w0 + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4);
}}

TB_EXPORT void tbx_reset(double* io) {{
    double* s = io + ST;
    int i;
    for (i = 0; i < 15; ++i) s[i] = 0.0;
    s[S_CN] = s[X_CN] = io[PAR + N0];
    s[H0] = NAN;
}}

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {{
    (void)io; (void)msg; (void)n;
    return 0;
}}

TB_EXPORT int tbx_eval(double* io) {{
    const double* p = io + PAR;
    double* s = io + ST;
    double h = io[2], V = py_max(io[3], 100.0), gam = io[4], chi = io[5], phi = io[6];
    double t = s[T0] + s[K] * io[H], chi_ref = p[HEADING], g_ref, bank_ref, n, p_t;
    int fixed_bank = 0;
    if (isnan(s[H0])) s[H0] = isnan(p[ALTITUDE]) ? h : p[ALTITUDE];
    if (s[BACK] != 0.0) {{
        chi_ref = s[BACK_CHI];
        g_ref = s[BACK_GAM];
        bank_ref = 0.0;
        fixed_bank = 1;
    }} else if (!isnan(p[T_PUSH]) && t >= p[T_PUSH]) {{
        double g = p[GAMMA];
        g_ref = g < 0 ? py_max(g, -p[RATE] * (t - p[T_PUSH])) : py_min(g, p[RATE] * (t - p[T_PUSH]));
        bank_ref = p[BANK];
        fixed_bank = !isnan(p[BANK]);
    }} else {{
        g_ref = py_max(-p[GAMMA_LIM], py_min(p[GAMMA_LIM], p[K_H] * (s[H0] - h) / V));
        bank_ref = 0.0;
    }}
    if (!fixed_bank) bank_ref = py_max(-p[BANK_MAX], py_min(p[BANK_MAX], p[K_CHI] * wrap(chi_ref - chi) * V / G_FT));
    p_t = py_max(-p[P_MAX], py_min(p[P_MAX], p[K_PHI] * wrap(bank_ref - phi)));
    n = cos(gam) / py_max(cos(phi), 0.3) + p[K_GAM] * (g_ref - gam) * V / G_FT;
    n = py_max(p[N_LO], py_min(p[N_HI], n));
    s[X_CN] = s[S_CN]; s[X_VN] = s[S_VN]; s[X_CP] = s[S_CP]; s[X_VP] = s[S_VP];
    shape(p, &s[X_CN], &s[X_VN], n, p[N_RATE], io[H]);
    shape(p, &s[X_CP], &s[X_VP], p_t, p[P_RATE], io[H]);
    io[OUT] = s[X_CN];
    io[OUT + 1] = s[X_CP];
    return 0;
}}

TB_EXPORT int tbx_advance(double* io) {{
    double* s = io + ST;
    s[S_CN] = s[X_CN]; s[S_VN] = s[X_VN]; s[S_CP] = s[X_CP]; s[S_VP] = s[X_VP];
    if (isnan(s[H0])) s[H0] = isnan(io[PAR + ALTITUDE]) ? io[2] : io[PAR + ALTITUDE];
    if (io[PAR + AWARE] != 0.0) {{
        if (io[NIN - 1] != 0.0) {{
            s[SEEN] = 1.0;
        }} else if (s[SEEN] != 0.0 && s[BACK] == 0.0) {{
            s[BACK] = 1.0;
            s[BACK_GAM] = py_max(0.0, io[4]);
            s[BACK_CHI] = io[5];
        }}
    }}
    s[K] += 1.0;
    return 0;
}}
"""


def guided_pilot_form(blk) -> CForm:
    """The C form of a :class:`~testbed.rta.blocks.GuidedPilotBlock` (its parameters as buffer parameters).

    The pilot's clock is ``t0 + k h`` (``k`` steps taken, ``h`` the block's step; :func:`start_clock`), which is
    the master's ``t`` for a block stepped at every communication point.

    Parameters
    ----------
    blk : GuidedPilotBlock
    """
    nan = math.nan
    names = [p.name for p in blk.inputs]
    nin = len(names)
    sh = blk.stick.sh
    par_vals = [blk.heading, nan if blk.altitude is None else blk.altitude, nan if blk.t_push is None else blk.t_push,
                blk.gamma, nan if blk.bank is None else blk.bank, blk.rate, blk.bank_max, blk.p_max, blk.k_chi,
                blk.k_phi, blk.k_h, blk.gamma_lim, blk.k_gam, sh.k_c, sh.k_v, sh.n_rate, sh.p_rate, -1.0, 6.0,
                blk.stick.n0, 1.0 if blk.aware else 0.0]
    par, out = nin, nin + len(_PILOT_PARAMS)
    st = out + 2
    h = st + 15
    src = TB_EXPORT_PREAMBLE + _HELPERS + _PILOT_C.format(g_ft=c_double(32.174), nin=nin, par=par, out=out, st=st,
                                                          h=h)
    ins = _vars(names, 0, [p.unit for p in blk.inputs])
    params = _vars(_PILOT_PARAMS, par, starts=par_vals)
    outs = _vars(["n_cmd", "p_cmd"], out, ["", "rad/s"])
    return CForm(blk.name, "guided pilot (heading, altitude, scripted dive)", "C pilot guidance and stick shaper",
                 src, h + 1, h, ins, params, outs, stateful=True)


# -- the F-16 inner loops ---------------------------------------------------------------------------------------

_LOOP_C = r"""
enum { N_CMD, P_CMD, NZ, P, K_P, K_I, K_R, K_FF, ELEV, AIL, INTEG, H };

TB_EXPORT void tbx_reset(double* io) { io[INTEG] = 0.0; }

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {
    (void)io; (void)msg; (void)n;
    return 0;
}

TB_EXPORT int tbx_eval(double* io) {
    double e = io[N_CMD] - io[NZ];
    double de = -(io[K_P] * e + io[K_I] * io[INTEG]);
    double da = io[K_FF] * io[P_CMD] + io[K_R] * (io[P_CMD] - io[P]);
    io[ELEV] = py_min(py_max(de, -1.0), 1.0);
    io[AIL] = py_min(py_max(da, -1.0), 1.0);
    return 0;
}

TB_EXPORT int tbx_advance(double* io) {
    double e = io[N_CMD] - io[NZ];
    double de = -(io[K_P] * e + io[K_I] * io[INTEG]);
    if ((-1.0 < de && de < 1.0) || (de >= 1.0 && e > 0) || (de <= -1.0 && e < 0)) io[INTEG] += e * io[H];
    return 0;
}
"""


def inner_loop_form(blk) -> CForm:
    """The C form of an :class:`~testbed.predictive.blocks.F16InnerLoopBlock`.

    Parameters
    ----------
    blk : F16InnerLoopBlock
    """
    lp = blk.loop
    ins = _vars(["n_cmd", "p_cmd", "nz", "p"], 0, ["", "rad/s", "", "rad/s"])
    params = _vars(["k_p", "k_i", "k_r", "k_ff"], 4, starts=[lp.k_p, lp.k_i, lp.k_r, lp.k_ff])
    outs = _vars(["elevator", "aileron"], 8)
    return CForm(blk.name, "F-16 load-factor and roll-rate inner loops", "C PI / P loops",
                 TB_EXPORT_PREAMBLE + _HELPERS + _LOOP_C, 12, 11, ins, params, outs, stateful=True)


# -- the separation monitor -------------------------------------------------------------------------------------

_SEP_C = r"""
#define NA {na}
#define PAR {par}
#define OUT {out}

TB_EXPORT void tbx_reset(double* io) {{ (void)io; }}

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {{
    (void)io; (void)msg; (void)n;
    return 0;
}}

TB_EXPORT int tbx_eval(double* io) {{
    double lat0 = io[PAR], lon0 = io[PAR + 1], kn = io[PAR + 2], ke = io[PAR + 3];
    double pos[NA][3], dmin = INFINITY, hmin = INFINITY, vmin = 0.0;
    int i, j, k = 3;
    for (i = 0; i < NA; ++i) {{
        pos[i][0] = (io[3 * i] - lat0) * kn / {ft};
        pos[i][1] = (io[3 * i + 1] - lon0) * ke / {ft};
        pos[i][2] = io[3 * i + 2];
    }}
    for (i = 0; i < NA; ++i) {{
        for (j = i + 1; j < NA; ++j) {{
            double dn = pos[i][0] - pos[j][0], de = pos[i][1] - pos[j][1], dz = pos[i][2] - pos[j][2];
            double dh = sqrt(dn * dn + de * de), d = sqrt(dn * dn + de * de + dz * dz);
            io[OUT + k++] = d;
            if (d < dmin) {{
                dmin = d;
                vmin = fabs(dz);
            }}
            hmin = py_min(hmin, dh);
        }}
    }}
    io[OUT] = dmin;
    io[OUT + 1] = hmin;
    io[OUT + 2] = vmin;
    return 0;
}}

TB_EXPORT int tbx_advance(double* io) {{
    (void)io;
    return 0;
}}
"""


def separation_form(blk) -> CForm:
    """The C form of a :class:`~testbed.rta.traffic.SeparationMonitorBlock` (stateless).

    Parameters
    ----------
    blk : SeparationMonitorBlock
    """
    na = len(blk.aircraft)
    nin, nout = 3 * na, len(blk.outputs)
    src = TB_EXPORT_PREAMBLE + _HELPERS + _SEP_C.format(na=na, par=nin, out=nin + 4, ft=c_double(0.3048))
    ins = _vars([p.name for p in blk.inputs], 0, [p.unit for p in blk.inputs])
    params = _vars(["lat0", "lon0", "k_north", "k_east"], nin, starts=list(blk._map))
    outs = _vars([p.name for p in blk.outputs], nin + 4, ["ft"] * nout)
    return CForm(blk.name, f"separation monitor of {na} aircraft", "C pairwise distances", src, nin + 4 + nout + 1,
                 nin + 4 + nout, ins, params, outs, stateful=False)


# -- the traffic data link --------------------------------------------------------------------------------------

_LINK_C = r"""
#include <stddef.h>
#define NA {na}
#define NF {nf}
#define NIN (NA * (NF + 2))
#define PAR NIN
#define OUT (PAR + 2)
#define NOUT (NA * (NF + 3))
#define ST (OUT + NOUT)
#define Q {q}
#define H {h}
/* state: index of the next sample, the samples in flight (count, first, ring of (time, states)), the delivered
   sample (set, time, states), the intents in flight (count, first, ring of (time, intents)), the delivered intents,
   then the clock */
enum {{ M, QN, QH, HSET, HT, IN, IH, HELD }};
#define T0 (H - 2 - ST) /* the clock (start_clock in Python): start time and steps taken, just before h */
#define K (H - 1 - ST)
#define INT (HELD + NA * NF)
#define QUEUE (INT + NA)
#define IQ (QUEUE + Q * (1 + NA * NF))

static double now_of(const double* io) {{ return io[ST + T0] + io[ST + K] * io[H]; }}

static void gather(const double* io, double* x) {{
    int i, k;
    for (i = 0; i < NA; ++i)
        for (k = 0; k < NF; ++k) x[i * NF + k] = io[i * (NF + 2) + k];
}}

TB_EXPORT void tbx_reset(double* io) {{
    double* s = io + ST;
    int i;
    for (i = 0; i < H - ST; ++i) s[i] = 0.0;
    for (i = 0; i < NA; ++i) s[INT + i] = -1.0;
}}

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {{
    (void)io; (void)msg; (void)n;
    return 0;
}}

/* the outputs at t: the sampling, deliveries and intents of this point as tbx_advance will commit them */
TB_EXPORT int tbx_eval(double* io) {{
    const double* s = io + ST;
    double t = now_of(io), eps = 1e-9 * py_max(1.0, fabs(t)), period = io[PAR], latency = io[PAR + 1];
    double cur[NA * NF], ht = s[HT], age;
    const double *held = s[HSET] != 0.0 ? s + HELD : NULL, *intent = s + INT;
    int now = t + eps >= s[T0] + s[M] * period, qn = (int)s[QN], qh = (int)s[QH], i, k;
    gather(io, cur);
    for (i = 0; i < qn; ++i) {{
        const double* rec = s + QUEUE + ((qh + i) % Q) * (1 + NA * NF);
        if (!(rec[0] + latency <= t + eps)) break;
        held = rec + 1;
        ht = rec[0];
    }}
    if (i == qn && now && t + latency <= t + eps) {{
        held = cur;
        ht = t;
    }}
    if (held == NULL) {{
        if (qn > 0) {{
            held = s + QUEUE + qh * (1 + NA * NF) + 1;
            ht = s[QUEUE + qh * (1 + NA * NF)];
        }} else {{
            held = cur;
            ht = t;
        }}
    }}
    for (i = 0; i < (int)s[IN]; ++i) {{
        const double* rec = s + IQ + (((int)s[IH] + i) % Q) * (1 + NA);
        if (!(rec[0] < t - eps && rec[0] + latency <= t + eps)) break;
        intent = rec + 1;
    }}
    age = t - ht;
    for (i = 0; i < NA; ++i) {{
        double* o = io + OUT + i * (NF + 3);
        for (k = 0; k < NF; ++k) o[k] = held[i * NF + k];
        o[NF] = age;
        o[NF + 1] = intent[i];
        o[NF + 2] = age;
    }}
    return 0;
}}

TB_EXPORT int tbx_advance(double* io) {{
    double* s = io + ST;
    double t = now_of(io), eps = 1e-9 * py_max(1.0, fabs(t)), period = io[PAR], latency = io[PAR + 1];
    int sampled = 0, i, k;
    if (t + eps >= s[T0] + s[M] * period) {{
        double* rec;
        if ((int)s[QN] == Q) return 1; /* more samples in flight than the ring holds */
        rec = s + QUEUE + (((int)s[QH] + (int)s[QN]) % Q) * (1 + NA * NF);
        rec[0] = t;
        gather(io, rec + 1);
        s[QN] += 1.0;
        s[M] = floor((t - s[T0]) / period + 1e-6) + 1.0;
        sampled = 1;
    }}
    while (s[QN] > 0.0) {{
        double* rec = s + QUEUE + (int)s[QH] * (1 + NA * NF);
        if (!(rec[0] + latency <= t + eps)) break;
        s[HT] = rec[0];
        for (k = 0; k < NA * NF; ++k) s[HELD + k] = rec[1 + k];
        s[HSET] = 1.0;
        s[QH] = (double)(((int)s[QH] + 1) % Q);
        s[QN] -= 1.0;
    }}
    if (s[HSET] == 0.0) {{ /* before the first delivery: the picture of t0 */
        double* rec = s + QUEUE + (int)s[QH] * (1 + NA * NF);
        s[HT] = rec[0];
        for (k = 0; k < NA * NF; ++k) s[HELD + k] = rec[1 + k];
        s[HSET] = 1.0;
    }}
    while (s[IN] > 0.0) {{
        double* rec = s + IQ + (int)s[IH] * (1 + NA);
        if (!(rec[0] < t - eps && rec[0] + latency <= t + eps)) break;
        for (i = 0; i < NA; ++i) s[INT + i] = rec[1 + i];
        s[IH] = (double)(((int)s[IH] + 1) % Q);
        s[IN] -= 1.0;
    }}
    if (sampled) {{
        double* rec;
        if ((int)s[IN] == Q) return 1;
        rec = s + IQ + (((int)s[IH] + (int)s[IN]) % Q) * (1 + NA);
        rec[0] = t;
        for (i = 0; i < NA; ++i)
            rec[1 + i] = io[i * (NF + 2) + NF] != 0.0 ? io[i * (NF + 2) + NF + 1] : -1.0;
        s[IN] += 1.0;
    }}
    s[K] += 1.0;
    return 0;
}}
"""


def link_form(blk) -> CForm:
    """The C form of a :class:`~testbed.rta.traffic.TrafficLinkBlock`: rings of the samples and intents in flight.

    Its clock is ``t0 + k h`` as the pilot's (:func:`start_clock`).

    Parameters
    ----------
    blk : TrafficLinkBlock
    """
    na, nf = len(blk.aircraft), blk._nf
    q = int(blk.latency / blk.period) + 3  # samples in flight: latency / period, one being taken, one margin
    nin = na * (nf + 2)
    out = nin + 2
    nout = na * (nf + 3)
    st = out + nout
    n_state = 9 + na * nf + na + q * (1 + na * nf) + q * (1 + na)
    h = st + n_state
    src = TB_EXPORT_PREAMBLE + _HELPERS + _LINK_C.format(na=na, nf=nf, q=q, h=h)
    ins = _vars([p.name for p in blk.inputs], 0, [p.unit for p in blk.inputs])
    params = _vars(["period", "latency"], nin, ["s", "s"], [blk.period, blk.latency])
    outs = _vars([e for p in blk.outputs for e in p.element_names()], out)
    return CForm(blk.name, f"traffic data link of {na} aircraft", "C sample and intent rings", src, h + 1, h, ins,
                 params, outs, stateful=True)
