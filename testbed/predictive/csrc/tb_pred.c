/* One step of a predictive safety filter: rollout with forward sensitivities, reduction, one-row box QP.
 *
 * Appended by testbed.predictive.engine after the casadi-generated functions
 *   tbp_pre(x, p)   -> u_ref (NU)                  (escape command u0, or zeros)
 *   tbp_start(x, p) -> (S0, f0, AS0, values0, gS0)
 *   tbp_step(x, S, f, AS, p) -> (x+, S+, f+, AS+, X_sub (NX x M), V_sub (NV x M), G_sub (NQ x M))
 *                   (RK4 map, its forward sensitivity, and M dense-output samples of h [, escape event]
 *                    and grad h . S per step)
 *   tbp_xstep(x, f, p) -> (x+, f+, X_sub, V_sub)        (the same step without sensitivities: pass 1)
 *   tbp_sstep(x, S, f, AS, p) -> (x+, S+, f+, AS+)      (the same step without samples: pass 2)
 * and with TB_HBOUND 1 (a PB-CBF given a lower bound of h over a box) instead of tbp_xstep in pass 1
 *   tbp_bstep(x, f, p) -> (x+, f+, X_sub, E_sub (events, (NV - 1) x M), bound of h over the step's box)
 *   tbp_hsub(X_sub, p) -> h at the M samples              (called only when the bound does not clear the step)
 * (p: the TB_NPAR parameters of the prediction at io[TB_PAR], a terrain table)
 * and the #defines TB_* (sizes, mode, gains) and the arrays tb_w, tb_lo, tb_hi (TB_EXPORT comes from the
 * C-form preamble of testbed.native.cform: visible in-process, hidden in an FMU).
 *
 * Mode 1, prediction-based CBF (Mesbah et al.): the escape path is integrated until the escape event
 * is <= 0 (or the horizon ends); h_P is the refined minimum of h on it, a = grad h_P . G(x) and the row is
 * a . (u - u0) + alpha h_P >= 0.  Infeasible: u = u0 (backup, policy 3).
 * Mode 2, predictive CBF (Breeden and Panagou): the nominal path is integrated over the horizon (stopping
 * once its first unsafe interval is over); H = h(tau_1) + gamma (R - t)^p; seeds [f(x), g(x)] give
 * (L_f H, L_g H) and the row is L_g H u >= -alpha H - L_f H.  Infeasible: the box point that maximises
 * the row (policy 4).
 * Same arithmetic, in the same order, as testbed/predictive/sensitivity.py (the Python reference).
 * Two passes (see testbed.predictive.engine): the path and every sample's values, then the sensitivities
 * only up to the samples whose gradients the reduction reads; tbp_g holds valid entries only there.
 */
#include <math.h>
#include <string.h>
#include <time.h>

static double tbp_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double tbp_clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static double tbp_row(const double* a, const double* un, const double* dirn, double lam, double* u) {
    double g = 0.0;
    int j;
    for (j = 0; j < TB_NU; ++j) {
        u[j] = tbp_clip(un[j] + lam * dirn[j], tb_lo[j], tb_hi[j]);
        g += a[j] * u[j];
    }
    return g;
}

/* min (u-un)' W (u-un) s.t. a.u >= b, lo <= u <= hi; returns 0 inactive, 1 active, 2 infeasible */
static int tbp_box_row_qp(const double* un, const double* a, double b, double* u) {
    double dirn[TB_NU], lams[2 * TB_NU + 1], best[TB_NU], tmp[TB_NU];
    double g0 = 0.0, gmax = 0.0, tol, absu = 0.0, lam_prev, g_prev, gl, lam_s, frac, slope;
    int j, i, nl = 0, same = 1;
    for (j = 0; j < TB_NU; ++j) {
        u[j] = tbp_clip(un[j], tb_lo[j], tb_hi[j]);
        if (u[j] != un[j]) same = 0;
        g0 += a[j] * u[j];
        absu += fabs(a[j]) * fabs(u[j]);
    }
    tol = 1e-12 * (1.0 + fabs(b) + absu);
    if (g0 >= b - tol) return same ? 0 : 1;
    for (j = 0; j < TB_NU; ++j) {
        best[j] = a[j] > 0.0 ? tb_hi[j] : (a[j] < 0.0 ? tb_lo[j] : u[j]);
        if (a[j] != 0.0) gmax += a[j] * best[j];
    }
    if (!(gmax >= b - tol)) {
        for (j = 0; j < TB_NU; ++j) u[j] = best[j];
        return 2;
    }
    for (j = 0; j < TB_NU; ++j) {
        dirn[j] = a[j] / tb_w[j];
        if (dirn[j] == 0.0) continue;
        if (isfinite(tb_lo[j])) { double l = (tb_lo[j] - un[j]) / dirn[j]; if (l > 0.0) lams[nl++] = l; }
        if (isfinite(tb_hi[j])) { double l = (tb_hi[j] - un[j]) / dirn[j]; if (l > 0.0) lams[nl++] = l; }
    }
    for (i = 1; i < nl; ++i) {  /* insertion sort */
        double v = lams[i];
        int k = i - 1;
        while (k >= 0 && lams[k] > v) { lams[k + 1] = lams[k]; --k; }
        lams[k + 1] = v;
    }
    lam_prev = 0.0;
    g_prev = g0;
    for (i = 0; i < nl; ++i) {
        gl = tbp_row(a, un, dirn, lams[i], tmp);
        if (gl >= b) {
            frac = gl > g_prev ? (b - g_prev) / (gl - g_prev) : 1.0;
            lam_s = lam_prev + frac * (lams[i] - lam_prev);
            tbp_row(a, un, dirn, lam_s, u);
            return 1;
        }
        lam_prev = lams[i];
        g_prev = gl;
    }
    slope = tbp_row(a, un, dirn, lam_prev + 1.0, tmp) - g_prev;
    lam_s = lam_prev + (b - g_prev) / slope;
    tbp_row(a, un, dirn, lam_s, u);
    return 1;
}

/* parabolic refinement at k (neighbours in [lo, hi]); gs: d s / d(state) along the seeds */
static void tbp_refine(const double* h, const double* g, int k, int lo, int hi, double* hs, double* gh, double* s,
                       double* gs, int one_sided) {
    int j;
    double a, b, c, d1, d2, w0, w1, w2;
    if (one_sided && k == lo && hi >= lo + 2) {
        /* a minimum at the first sample with the parabola's vertex after it: refine through lo .. lo + 2 */
        a = h[k]; b = h[k + 1]; c = h[k + 2];
        d1 = a - c;
        d2 = a - 2.0 * b + c;
        if (d2 > 1e-300) {
            double s1 = d1 / (2.0 * d2);
            if (s1 > -1.0 && s1 < 0.0) {
                *hs = b - d1 * d1 / (8.0 * d2);
                w0 = 0.5 * s1 * (s1 - 1.0);
                w1 = 1.0 - s1 * s1;
                w2 = 0.5 * s1 * (s1 + 1.0);
                for (j = 0; j < TB_NQ; ++j) {
                    gh[j] = w0 * g[k * TB_NQ + j] + w1 * g[(k + 1) * TB_NQ + j] + w2 * g[(k + 2) * TB_NQ + j];
                    gs[j] = ((d2 - d1) * g[k * TB_NQ + j] + 2.0 * d1 * g[(k + 1) * TB_NQ + j]
                             - (d2 + d1) * g[(k + 2) * TB_NQ + j]) / (2.0 * d2 * d2);
                }
                *s = s1 + 1.0;
                return;
            }
        }
    }
    if (k <= lo || k >= hi) goto plain;
    a = h[k - 1]; b = h[k]; c = h[k + 1];
    d1 = a - c;
    d2 = a - 2.0 * b + c;
    if (!(d2 > 1e-300)) goto plain;
    *s = d1 / (2.0 * d2);
    *hs = b - d1 * d1 / (8.0 * d2);
    w0 = 0.5 * (*s) * ((*s) - 1.0);
    w1 = 1.0 - (*s) * (*s);
    w2 = 0.5 * (*s) * ((*s) + 1.0);
    for (j = 0; j < TB_NQ; ++j) {
        gh[j] = w0 * g[(k - 1) * TB_NQ + j] + w1 * g[k * TB_NQ + j] + w2 * g[(k + 1) * TB_NQ + j];
        gs[j] = ((d2 - d1) * g[(k - 1) * TB_NQ + j] + 2.0 * d1 * g[k * TB_NQ + j]
                 - (d2 + d1) * g[(k + 1) * TB_NQ + j]) / (2.0 * d2 * d2);
    }
    return;
plain:
    *hs = h[k];
    *s = 0.0;
    for (j = 0; j < TB_NQ; ++j) { gh[j] = g[k * TB_NQ + j]; gs[j] = 0.0; }
}

#define TB_NS (TB_N * TB_M + 1)
static double tbp_h[TB_NS], tbp_ev[TB_NS], tbp_g[TB_NS * TB_NQ];
/* safety margin of the skip test, relative to 1 + |h|: far above the roundoff of h and of the bound */
#define TB_HMARGIN 1e-9
static int tbp_nskip;

/* steps of the last prediction whose inner samples of h were skipped (tests, benchmarks) */
TB_EXPORT int tbp_skipped_steps(void) { return tbp_nskip; }

typedef struct {
    int kmin, kend, kc, closed, stop;
    double xc[TB_NX];
} tbp_track;

/* record sample i (values already stored); returns 1 when the prediction may stop */
static int tbp_visit(tbp_track* tr, int i, const double* xi) {
#if TB_MODE == 1
    if (tbp_h[i] < tbp_h[tr->kmin]) { tr->kmin = i; memcpy(tr->xc, xi, sizeof(tr->xc)); }
    if (tbp_ev[i] <= 0.0) { tr->kend = i; return 1; }
#else
    if (tr->kc < 0) {
        if (tbp_h[i] < 0.0) { tr->kc = i; tr->kmin = i; memcpy(tr->xc, xi, sizeof(tr->xc)); }
        else if (tbp_h[i] < tbp_h[tr->kmin]) { tr->kmin = i; memcpy(tr->xc, xi, sizeof(tr->xc)); }
    } else if (!tr->closed) {
        if (tbp_h[i] >= 0.0) tr->closed = 1;
        else if (tbp_h[i] < tbp_h[tr->kmin]) { tr->kmin = i; memcpy(tr->xc, xi, sizeof(tr->xc)); }
    }
    /* the sample that closes the first unsafe interval is the last one the refinement needs */
    if (tr->closed) { tr->kend = i; return 1; }
#endif
    return 0;
}

TB_EXPORT int tbp_filter_step(double* io) {
    double t_start = tbp_now();
    const double* x0 = io;
    const double* un = io + TB_NX;
    double* out = io + TB_OUT;
    double x[TB_NX], S[TB_NX * TB_NQ], f[TB_NX], AS[TB_NX * TB_NQ];
    double S0[TB_NX * TB_NQ], f0[TB_NX], AS0[TB_NX * TB_NQ];
    double xn[TB_NX], Sn[TB_NX * TB_NQ], fn[TB_NX], ASn[TB_NX * TB_NQ];
    double Xsub[TB_NX * TB_M], Vsub[TB_NV * TB_M + 1], v0[TB_NV + 1];
    double uref[TB_NU], u[TB_NU], a[TB_NU];
    double hs, s, gh[TB_NQ], gs[TB_NQ], hP, t_crit, t_end, flag, b, drift, margin;
    const double sdt = TB_DT / TB_M;
    const casadi_real* arg[TB_SZ_ARG + 1];
    casadi_real* res[TB_SZ_RES + 1];
    casadi_int iw[TB_SZ_IW + 1];
    casadi_real w[TB_SZ_W + 1];
    tbp_track tr;
    int k, j, i, nsamp, status, policy = 0, stop = 0;
    double moved = 0.0;

    tr.kmin = 0; tr.kend = TB_NS - 1; tr.kc = -1; tr.closed = 0;
    memcpy(tr.xc, x0, sizeof(tr.xc));
    arg[0] = x0; arg[1] = io + TB_PAR; res[0] = uref; tbp_pre(arg, res, iw, w, 0);
    arg[0] = x0; arg[1] = io + TB_PAR; res[0] = S0; res[1] = f0; res[2] = AS0; res[3] = v0; res[4] = tbp_g;
    tbp_start(arg, res, iw, w, 0);
    tbp_h[0] = v0[0];
    tbp_ev[0] = TB_NV > 1 ? v0[1] : 1.0;
    stop = tbp_visit(&tr, 0, x0);
    nsamp = 1;
    /* pass 1: the path and its samples, no sensitivities (the reduction needs the values at every sample) */
    memcpy(x, x0, sizeof(x));
    memcpy(f, f0, sizeof(f));
    tbp_nskip = 0;
    for (k = 0; k < TB_N && !stop; ++k) {
#if TB_HBOUND
        /* h at the step's samples only if the step's box bound leaves room for a new minimum: a skipped
         * sample is above the minimum so far (so above the final one, never a tie), its h stays NaN (never
         * a minimum in tbp_visit) and pass 2 fills it if the refinement reads it */
        double esub[(TB_NV > 1 ? TB_NV - 1 : 1) * TB_M], bound, hsub[TB_M], hbest;
        int skip;
        arg[0] = x; arg[1] = f; arg[2] = io + TB_PAR;
        res[0] = xn; res[1] = fn; res[2] = Xsub; res[3] = esub; res[4] = &bound;
        tbp_bstep(arg, res, iw, w, 0);
        hbest = tbp_h[tr.kmin];
        skip = bound - TB_HMARGIN * (1.0 + fabs(hbest)) > hbest;
        if (skip) {
            ++tbp_nskip;
        } else {
            arg[0] = Xsub; arg[1] = io + TB_PAR; res[0] = hsub;
            tbp_hsub(arg, res, iw, w, 0);
        }
        for (j = 0; j < TB_M; ++j) {
            i = k * TB_M + j + 1;
            tbp_h[i] = skip ? NAN : hsub[j];
            tbp_ev[i] = TB_NV > 1 ? esub[j * (TB_NV - 1)] : 1.0;
            nsamp = i + 1;
            if (tbp_visit(&tr, i, Xsub + j * TB_NX)) { stop = 1; break; }
        }
#else
        arg[0] = x; arg[1] = f; arg[2] = io + TB_PAR;
        res[0] = xn; res[1] = fn; res[2] = Xsub; res[3] = Vsub;
        tbp_xstep(arg, res, iw, w, 0);
        for (j = 0; j < TB_M; ++j) {
            i = k * TB_M + j + 1;
            tbp_h[i] = Vsub[j * TB_NV];
            tbp_ev[i] = TB_NV > 1 ? Vsub[j * TB_NV + 1] : 1.0;
            nsamp = i + 1;
            if (tbp_visit(&tr, i, Xsub + j * TB_NX)) { stop = 1; break; }
        }
#endif
        memcpy(x, xn, sizeof(x));
        memcpy(f, fn, sizeof(f));
    }
    /* pass 2: the sensitivities, only as far as the samples whose gradients the reduction reads (the refined
     * minimum's neighbours; for mode 2 also the first crossing), and grad h . S only in the steps that hold
     * them.  The same expressions as pass 1 for the path, so the same path to the last bit. */
    {
        int need_lo, need_hi, k_lo, k_hi;
#if TB_MODE == 1
        /* tbp_refine reads the neighbours only for an interior minimum */
        need_lo = tr.kmin > 0 && tr.kmin < tr.kend ? tr.kmin - 1 : tr.kmin;
        need_hi = tr.kmin > 0 && tr.kmin < tr.kend ? tr.kmin + 1 : tr.kmin;
#else
        need_lo = (tr.kc >= 0 ? tr.kc : tr.kmin) - 1;
        need_hi = tr.kmin + 2;
        if (need_hi > nsamp - 1) need_hi = nsamp - 1;
#endif
        if (need_lo < 1) need_lo = 1; /* sample 0's gradient comes from tbp_start */
        k_lo = (need_lo - 1) / TB_M;  /* sample i >= 1 lies in step (i - 1) / M */
        k_hi = need_hi >= 1 ? (need_hi - 1) / TB_M : -1;
        memcpy(x, x0, sizeof(x));
        memcpy(f, f0, sizeof(f));
        memcpy(S, S0, sizeof(S));
        memcpy(AS, AS0, sizeof(AS));
        for (k = 0; k <= k_hi; ++k) {
            arg[0] = x; arg[1] = S; arg[2] = f; arg[3] = AS; arg[4] = io + TB_PAR;
            res[0] = xn; res[1] = Sn; res[2] = fn; res[3] = ASn;
            if (k < k_lo) {
                tbp_sstep(arg, res, iw, w, 0);
            } else {
                res[4] = Xsub; res[5] = Vsub; res[6] = tbp_g + (k * TB_M + 1) * TB_NQ;
                tbp_step(arg, res, iw, w, 0);
#if TB_HBOUND
                for (j = 0; j < TB_M; ++j) tbp_h[k * TB_M + j + 1] = Vsub[j * TB_NV]; /* skipped samples */
#endif
            }
            memcpy(x, xn, sizeof(x));
            memcpy(S, Sn, sizeof(S));
            memcpy(f, fn, sizeof(f));
            memcpy(AS, ASn, sizeof(AS));
        }
    }
#if TB_MODE == 1
    tbp_refine(tbp_h, tbp_g, tr.kmin, 0, tr.kend, &hs, gh, &s, gs, 0);
    hP = hs;
    t_crit = (tr.kmin + s) * sdt;
    t_end = tr.kend * sdt;
    flag = tbp_ev[tr.kend] <= 0.0 ? 1.0 : 0.0;
    drift = 0.0;
    for (j = 0; j < TB_NU; ++j) { a[j] = gh[j]; drift += a[j] * uref[j]; }
    b = drift - TB_ALPHA * hP;
#else
    {
        double r, gr[TB_NQ];
        int last = nsamp - 1;
        tbp_refine(tbp_h, tbp_g, tr.kmin, 0, last, &hs, gh, &s, gs, tr.kc < 0);
        t_crit = (tr.kmin + s) * sdt;
        if (tr.kc < 0) {
            r = t_crit;
            for (j = 0; j < TB_NQ; ++j) gr[j] = gs[j] * sdt;
            flag = 0.0;
        } else if (tr.kc == 0) {
            r = 0.0;
            for (j = 0; j < TB_NQ; ++j) gr[j] = 0.0;
            flag = 1.0;
        } else {
            int kc = tr.kc;
            double ha = tbp_h[kc - 1], hb = tbp_h[kc], den = ha - hb;
            r = (kc - 1 + ha / den) * sdt;
            for (j = 0; j < TB_NQ; ++j)
                gr[j] = sdt * (-hb * tbp_g[(kc - 1) * TB_NQ + j] + ha * tbp_g[kc * TB_NQ + j]) / (den * den);
            flag = 1.0;
        }
        /* m(r) = gamma r^p, m'(r) = gamma p r^(p-1) */
        double mval = TB_GAMMA * pow(r, TB_MPOW), mdot = TB_MPOW == 1.0 ? TB_GAMMA
                                                                      : TB_GAMMA * TB_MPOW * pow(r, TB_MPOW - 1.0);
        hP = hs + mval;
        t_end = r;
        drift = gh[0] + mdot * gr[0];
        for (j = 0; j < TB_NU; ++j) a[j] = gh[1 + j] + mdot * gr[1 + j];
        b = -TB_ALPHA * hP - drift;
    }
#endif
    status = tbp_box_row_qp(un, a, b, u);
    if (status == 2) {
#if TB_MODE == 1
        for (j = 0; j < TB_NU; ++j) u[j] = uref[j];
        policy = 3;
#else
        policy = 4;
#endif
    }
    /* hard bounds are hard: the escape command u0 need not respect them */
    for (j = 0; j < TB_NU; ++j) {
        double c = tbp_clip(u[j], tb_lo[j], tb_hi[j]);
        if (fabs(c - u[j]) > moved) moved = fabs(c - u[j]);
        u[j] = c;
    }
    margin = -b;
    for (j = 0; j < TB_NU; ++j) margin += a[j] * u[j];
    for (j = 0; j < TB_NU; ++j) { out[j] = u[j]; out[TB_NU + j] = un[j]; }
    k = 2 * TB_NU;
    out[k++] = (double)status;
    out[k++] = (double)policy;
    out[k++] = tbp_h[0];
    out[k++] = hP;
    out[k++] = t_crit;
    out[k++] = t_end;
    out[k++] = flag;
    out[k++] = b;
    out[k++] = margin;
    out[k++] = 0.0; /* solve time, below */
    out[k++] = (double)(nsamp - 1);
    for (j = 0; j < TB_NU; ++j) out[k++] = a[j];
    for (j = 0; j < TB_NX; ++j) out[k++] = tr.xc[j];
    for (j = 0; j < TB_NU; ++j) out[k++] = uref[j];
    out[k++] = drift;
    out[k++] = hP - tbp_h[0];
    out[k++] = moved;
    out[2 * TB_NU + 9] = tbp_now() - t_start;
    return status;
}
