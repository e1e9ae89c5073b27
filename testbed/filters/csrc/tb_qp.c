/*
 * testbed safety filter: one whole filter step in C.
 *
 * This file is a template: testbed.filters.codegen prepends a configuration
 * block (sizes, constant matrices, subset tables, the casadi-generated
 * barrier function tbf_rows) and compiles the result into a shared library.
 * The same source is meant to be reused by an FMU export.
 *
 * Algorithm (see testbed/filters/qp.py and active_set.py for the derivation):
 *   1. evaluate every CBF/CLF row  g_r . z >= beta_r  and the logged values
 *      with the casadi-generated function;
 *   2. bring rows and input bounds to the normal form
 *        min |y|^2  s.t.  c_i . y >= d_i,  |c_i| = 1,   z = z* + D y;
 *   3. if y = 0 is feasible the nominal command is returned (inactive);
 *      otherwise solve by the closed form (one row) or by exact active-set
 *      enumeration with a warm start from the previous active set;
 *   4. on infeasibility apply the configured policy (slack / clip / backup);
 *   5. clip the command to the hard input bounds (a solver tolerance, a slack
 *      solution or a backup law must never leave them; the clip output says
 *      by how much it moved the command), then write it and the signals.
 *
 * I/O: one double buffer io:
 *   io[0 .. TB_NX+TB_NP+TB_NU)   inputs: state, measured parameters, nominal command
 *   io[TB_OUT ..)                outputs (TB_NOUT_ALL values)
 *   io[TB_MEM .. TB_MEM+2)       memory: the previous active sets (warm start)
 *   io[TB_PAR .. TB_PAR+TB_NTH)  tunable parameters theta: the design model's tunable
 *                                parameters (passed to tbf_rows), then the tunable diagonal
 *                                entries of the cost H, the finite input bounds, the slack
 *                                penalty rho
 *   io[TB_DAT .. TB_DAT+TB_NDAT) data derived from theta by tb_filter_prepare: D = L^-T
 *                                (H = L L'), the normal-form bound rows, the bounds, 1/sqrt(rho)
 * tb_filter_prepare must run after every change of theta and before the first step.
 * No allocation, no global state: the functions are reentrant.
 */
#include <math.h>
#include <string.h>
#ifdef _WIN32
#include <windows.h>
#else
#include <time.h>
#endif

#ifndef TB_EXPORT
#if defined(_WIN32)
#define TB_EXPORT __declspec(dllexport)
#elif defined(__GNUC__)
#define TB_EXPORT __attribute__((visibility("default")))
#else
#define TB_EXPORT
#endif
#endif

#define TB_PAR_W (TB_NTHM)
#define TB_PAR_B (TB_PAR_W + TB_NTW)
#define TB_PAR_RHO (TB_PAR_B + TB_NB)

#define TB_DAT_D 0
#define TB_DAT_BROW (TB_NZ * TB_NZ)
#define TB_DAT_BNORM (TB_DAT_BROW + TB_NB * TB_NZ)
#define TB_DAT_UMIN (TB_DAT_BNORM + TB_NB)
#define TB_DAT_UMAX (TB_DAT_UMIN + TB_NU)
#define TB_DAT_RHOIS (TB_DAT_UMAX + TB_NU)
#define TB_DAT_DMAX (TB_DAT_RHOIS + 1)

#define TB_PRIMAL_TOL 1e-9
#define TB_DUAL_TOL 1e-9
#define TB_PIVOT_TOL 1e-12
#define TB_ZERO_ROW_TOL 1e-12

#define TB_OUT_U 0
#define TB_OUT_UNOM (TB_NU)
#define TB_OUT_DELTA (2 * TB_NU)
#define TB_OUT_STATUS (2 * TB_NU + TB_ND)
#define TB_OUT_MASK (TB_OUT_STATUS + 1)
#define TB_OUT_NACT (TB_OUT_STATUS + 2)
#define TB_OUT_POLICY (TB_OUT_STATUS + 3)
#define TB_OUT_TIME (TB_OUT_STATUS + 4)
#define TB_OUT_SLACK (TB_OUT_STATUS + 5)
#define TB_OUT_LOG (TB_OUT_STATUS + 6)
#define TB_OUT_MARGIN (TB_OUT_LOG + TB_NLOG)
#define TB_OUT_POWER (TB_OUT_MARGIN + TB_NR)
#define TB_OUT_CLIP (TB_OUT_POWER + TB_NPOW)
#define TB_OUT_RELAXED (TB_OUT_CLIP + 1)

#define TB_RAW_G 0
#define TB_RAW_B (TB_NR * TB_NZ)
#define TB_RAW_LOG (TB_RAW_B + TB_NR)
#define TB_RAW_VEL (TB_RAW_LOG + TB_NLOG)

#if TB_NV > TB_NC
#define TB_KMAX TB_NC
#else
#define TB_KMAX TB_NV
#endif

static double tb_now(void) {
#ifdef _WIN32
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
}

/* Derived data from theta: D = L^-T with H = L L' (H: tb_H0 with the tunable diagonal entries of theta),
 * the bound rows sign * D[var, :] / |.|, the bounds, 1/sqrt(rho).  Returns 0, or k + 1 when theta[k] is
 * not finite (or not positive where it must be), -1 when H is not positive definite, -2 - j when input j
 * has its lower bound above its upper bound. */
TB_EXPORT int tb_filter_prepare(double* io) {
    const double* th = io + TB_PAR;
    double* dat = io + TB_DAT;
    double H[TB_NZ][TB_NZ], L[TB_NZ][TB_NZ], Li[TB_NZ][TB_NZ];
    double* D = dat + TB_DAT_D;
    double dmax = 0.0;
    int i, j, k, t;
    for (k = 0; k < TB_NTH; ++k) {
        if (!isfinite(th[k])) return k + 1;
        if (tb_pos[k] && !(th[k] > 0.0)) return k + 1;
    }
    for (i = 0; i < TB_NZ; ++i)
        for (j = 0; j < TB_NZ; ++j) H[i][j] = tb_H0[i * TB_NZ + j];
    for (k = 0; k < TB_NTW; ++k) H[tb_tw_idx[k]][tb_tw_idx[k]] = th[TB_PAR_W + k];
    for (i = 0; i < TB_NZ; ++i) {
        for (j = 0; j <= i; ++j) {
            double s = H[i][j];
            for (t = 0; t < j; ++t) s -= L[i][t] * L[j][t];
            if (i == j) {
                if (!(s > 0.0)) return -1;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
        for (j = i + 1; j < TB_NZ; ++j) L[i][j] = 0.0;
    }
    /* Li = L^-1 (lower triangular), column by column */
    for (j = 0; j < TB_NZ; ++j) {
        for (i = 0; i < TB_NZ; ++i) {
            double s = (i == j) ? 1.0 : 0.0;
            if (i < j) {
                Li[i][j] = 0.0;
                continue;
            }
            for (t = j; t < i; ++t) s -= L[i][t] * Li[t][j];
            Li[i][j] = s / L[i][i];
        }
    }
    for (i = 0; i < TB_NZ; ++i)
        for (j = 0; j < TB_NZ; ++j) {
            D[i * TB_NZ + j] = Li[j][i];
            if (fabs(Li[j][i]) > dmax) dmax = fabs(Li[j][i]);
        }
    dat[TB_DAT_DMAX] = dmax;
    for (j = 0; j < TB_NU; ++j) {
        dat[TB_DAT_UMIN + j] = -INFINITY;
        dat[TB_DAT_UMAX + j] = INFINITY;
    }
    for (k = 0; k < TB_NB; ++k) {
        int var = tb_bvar[k];
        double nrm = 0.0;
        for (t = 0; t < TB_NZ; ++t) nrm += D[var * TB_NZ + t] * D[var * TB_NZ + t];
        nrm = sqrt(nrm);
        for (t = 0; t < TB_NZ; ++t) dat[TB_DAT_BROW + k * TB_NZ + t] = tb_bsign[k] * D[var * TB_NZ + t] / nrm;
        dat[TB_DAT_BNORM + k] = nrm;
        if (tb_bsign[k] > 0) dat[TB_DAT_UMIN + var] = th[TB_PAR_B + k];
        else dat[TB_DAT_UMAX + var] = th[TB_PAR_B + k];
    }
    for (j = 0; j < TB_NU; ++j)
        if (dat[TB_DAT_UMIN + j] > dat[TB_DAT_UMAX + j]) return -2 - j;
#if TB_HAS_RHO
    dat[TB_DAT_RHOIS] = 1.0 / sqrt(th[TB_PAR_RHO]);
#else
    dat[TB_DAT_RHOIS] = 1.0;
#endif
    return 0;
}

/* Divide d by its largest violation over valid rows (the QP solution is linear in d), so that
 * the tolerances are relative to the size of the correction; returns the factor. */
static double tb_scale(double* d, const int* valid) {
    double s = 0.0;
    int k;
    for (k = 0; k < TB_NC; ++k)
        if (valid[k] && d[k] > s) s = d[k];
    if (!(s > 0.0) || !isfinite(s)) s = 1.0;
    for (k = 0; k < TB_NC; ++k) d[k] /= s;
    return s;
}

#if TB_BACKEND == 1 || (TB_POLICY == 1 && TB_BACKEND != 2)
/* KKT test of one candidate active set S (size k); lam receives the multipliers. */
static int tb_try(int k, const unsigned char* S, int nc, double G[TB_NC][TB_NC], const double* d,
                  const int* valid, double* lam) {
    double L[TB_KMAX][TB_KMAX];
    double z[TB_KMAX];
    int i, j, t;
    for (i = 0; i < k; ++i)
        if (!valid[S[i]]) return 0;
    for (i = 0; i < k; ++i) {
        for (j = 0; j <= i; ++j) {
            double s = G[S[i]][S[j]];
            for (t = 0; t < j; ++t) s -= L[i][t] * L[j][t];
            if (i == j) {
                if (s <= TB_PIVOT_TOL) return 0;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    }
    for (i = 0; i < k; ++i) {
        double s = d[S[i]];
        for (t = 0; t < i; ++t) s -= L[i][t] * z[t];
        z[i] = s / L[i][i];
    }
    for (i = k - 1; i >= 0; --i) {
        double s = z[i];
        for (t = i + 1; t < k; ++t) s -= L[t][i] * lam[t];
        lam[i] = s / L[i][i];
        if (lam[i] < -TB_DUAL_TOL) return 0;
    }
    for (j = 0; j < nc; ++j) {
        double cy = 0.0;
        if (!valid[j]) continue;
        for (i = 0; i < k; ++i) cy += G[j][S[i]] * lam[i];
        if (cy < d[j] - TB_PRIMAL_TOL) return 0;
    }
    return 1;
}

/* Exact enumeration: warm start from *memmask, then the subset table. */
static int tb_enum(int n, double C[TB_NC][TB_NV], const double* d, const int* valid,
                   const unsigned char* table, int table_len, double* memmask, double* y,
                   unsigned long long* mask_out) {
    double G[TB_NC][TB_NC];
    double lam[TB_KMAX];
    unsigned char S[TB_KMAX];
    int i, j, t, k, pos, found = 0;
    const unsigned char* Sp = S;
    unsigned long long mask;
    for (i = 0; i < TB_NC; ++i) {
        for (j = 0; j <= i; ++j) {
            double s = 0.0;
            for (t = 0; t < n; ++t) s += C[i][t] * C[j][t];
            G[i][j] = s;
            G[j][i] = s;
        }
    }
    mask = (unsigned long long)(*memmask);
    k = 0;
    if (mask) {
        for (i = 0; i < TB_NC && k <= n; ++i)
            if (mask & (1ULL << i)) {
                if (k < TB_KMAX) S[k] = (unsigned char)i;
                ++k;
            }
        if (k >= 1 && k <= n && k <= TB_KMAX && tb_try(k, S, TB_NC, G, d, valid, lam)) found = 1;
    }
    pos = 0;
    while (!found && pos < table_len) {
        k = table[pos];
        Sp = table + pos + 1;
        if (k <= n && tb_try(k, Sp, TB_NC, G, d, valid, lam)) {
            for (i = 0; i < k; ++i) S[i] = Sp[i];
            found = 1;
        }
        pos += k + 1;
    }
    if (!found) return 0;
    for (t = 0; t < n; ++t) y[t] = 0.0;
    mask = 0;
    for (i = 0; i < k; ++i) {
        for (t = 0; t < n; ++t) y[t] += lam[i] * C[S[i]][t];
        mask |= 1ULL << S[i];
    }
    *memmask = (double)mask;
    *mask_out = mask;
    return 1;
}
#endif

#if TB_BACKEND == 0
/* Closed form: one row (index 0), optionally exact box clipping (see closed_form.py). */
static int tb_closed_form(double C[TB_NC][TB_NV], const double* d, const int* valid, double* y,
                          unsigned long long* mask_out) {
    int t;
    for (t = 0; t < TB_NV; ++t) y[t] = 0.0;
    *mask_out = 0;
#if TB_CF_MODE == 0
    if (valid[0] && d[0] > 0.0) {
        for (t = 0; t < TB_NZ; ++t) y[t] = d[0] * C[0][t];
        *mask_out = 1ULL;
    }
    return 1;
#else
    {
        double lo[TB_NZ], hi[TB_NZ];
        int lo_i[TB_NZ], hi_i[TB_NZ];
        int k, j, jr;
        double lo_j, hi_j, yj;
        int lo_s, hi_s;
        for (t = 0; t < TB_NZ; ++t) {
            lo[t] = -INFINITY; hi[t] = INFINITY; lo_i[t] = -1; hi_i[t] = -1;
        }
        for (k = 0; k < TB_NB; ++k) {
            int i = TB_NR + k;
            double c, v;
            j = 0;
            for (t = 1; t < TB_NZ; ++t)
                if (fabs(C[i][t]) > fabs(C[i][j])) j = t;
            c = C[i][j];
            v = d[i] / c;
            if (c > 0) {
                if (v > lo[j]) { lo[j] = v; lo_i[j] = i; }
            } else {
                if (v < hi[j]) { hi[j] = v; hi_i[j] = i; }
            }
        }
#if TB_CF_MODE == 1
        jr = 0;
#else
        jr = TB_CF_VAR;
#endif
        lo_j = lo[jr]; hi_j = hi[jr]; lo_s = lo_i[jr]; hi_s = hi_i[jr];
        if (valid[0]) {
            double c = C[0][jr], v = d[0] / c;
            if (c > 0) {
                if (v > lo_j) { lo_j = v; lo_s = 0; }
            } else {
                if (v < hi_j) { hi_j = v; hi_s = 0; }
            }
        }
        if (lo_j > hi_j + TB_PRIMAL_TOL) return 0;
        for (t = 0; t < TB_NZ; ++t) {
            if (t == jr) continue;
            y[t] = 0.0 < lo[t] ? lo[t] : (0.0 > hi[t] ? hi[t] : 0.0);
            if (y[t] > 0) *mask_out |= 1ULL << lo_i[t];
            if (y[t] < 0) *mask_out |= 1ULL << hi_i[t];
        }
        yj = 0.0 < lo_j ? lo_j : 0.0;
        if (yj > hi_j) yj = hi_j;
        y[jr] = yj;
        if (yj > 0) *mask_out |= 1ULL << lo_s;
        if (yj < 0) *mask_out |= 1ULL << hi_s;
        return 1;
    }
#endif
}
#endif

#if TB_BACKEND == 2
/* Tiered interval projection (one decision variable; see testbed/filters/priority.py): returns 1, or 2 when
 * the first tier had to be relaxed; y is always written; *relaxed gets the bit mask of the relaxed tiers. */
static int tb_tiers(double C[TB_NC][TB_NV], const double* d, const int* valid, double* y,
                    unsigned long long* mask_out, double* relaxed) {
    double lo = -INFINITY, hi = INFINITY, v;
    int lo_i = -1, hi_i = -1, k, r, l, status = 1;
    unsigned long long rel = 0;
    for (k = 0; k < TB_NB; ++k) {
        int i = TB_NR + k;
        double c = C[i][0];
        v = d[i] / c;
        if (c > 0 && v > lo) { lo = v; lo_i = i; }
        else if (c < 0 && v < hi) { hi = v; hi_i = i; }
    }
    for (l = 0; l < TB_NLEVELS; ++l) {
        double tl = -INFINITY, th = INFINITY;
        int tl_i = -1, th_i = -1;
        for (r = 0; r < TB_NCBF; ++r) {
            double c;
            if (tb_tier[r] != tb_levels[l] || !valid[r]) continue;
            c = C[r][0];
            v = d[r] / c;
            if (c > 0 && v > tl) { tl = v; tl_i = r; }
            else if (c < 0 && v < th) { th = v; th_i = r; }
        }
        if ((tl > lo ? tl : lo) <= (th < hi ? th : hi) + TB_PRIMAL_TOL) {
            if (tl > lo) { lo = tl; lo_i = tl_i; }
            if (th < hi) { hi = th; hi_i = th_i; }
            continue;
        }
        rel |= 1ULL << tb_levels[l];
        if (l == 0) status = 2;
        {
            double target = tl > th ? 0.5 * (tl + th) : (tl > hi ? tl : th);
            if (target < lo) target = lo;
            if (target > hi) target = hi;
            lo = hi = target;
            lo_i = hi_i = -1;
        }
    }
    v = 0.0 < lo ? lo : 0.0;
    if (v > hi) v = hi;
    y[0] = v;
    for (k = 1; k < TB_NV; ++k) y[k] = 0.0;
    *mask_out = 0;
    if (v > 0 && lo_i >= 0) *mask_out = 1ULL << lo_i;
    if (v < 0 && hi_i >= 0) *mask_out = 1ULL << hi_i;
    *relaxed = (double)rel;
    return status;
}
#endif

/* Clip the command to the hard input bounds; returns the largest move (0 when it was inside). */
static double tb_clip(double* z, const double* umin, const double* umax) {
    double moved = 0.0;
    int j;
    for (j = 0; j < TB_NU; ++j) {
        double v = z[j];
        if (v < umin[j]) v = umin[j];
        if (v > umax[j]) v = umax[j];
        if (fabs(v - z[j]) > moved) moved = fabs(v - z[j]);
        z[j] = v;
    }
    return moved;
}

/* Write the filtered command and every signal except the solve time and the clip. */
static void tb_signals(const double* raw, const double* unom, const double* z, int status, int policy,
                       unsigned long long mask, double* out) {
    int r, j, t, k;
    double slack = 0.0;
    for (j = 0; j < TB_NU; ++j) {
        out[TB_OUT_U + j] = z[j];
        out[TB_OUT_UNOM + j] = unom[j];
    }
    for (j = 0; j < TB_ND; ++j) out[TB_OUT_DELTA + j] = z[TB_NU + j];
    out[TB_OUT_STATUS] = (double)status;
    out[TB_OUT_MASK] = (double)mask;
    k = 0;
    for (t = 0; t < TB_NC; ++t)
        if (mask & (1ULL << t)) ++k;
    out[TB_OUT_NACT] = (double)k;
    out[TB_OUT_POLICY] = (double)policy;
    for (j = 0; j < TB_NLOG; ++j) out[TB_OUT_LOG + j] = raw[TB_RAW_LOG + j];
    for (r = 0; r < TB_NR; ++r) {
        const double* g = raw + TB_RAW_G + r * TB_NZ;
        double s = -raw[TB_RAW_B + r];
        for (j = 0; j < TB_NZ; ++j) s += g[j] * z[j];
        out[TB_OUT_MARGIN + r] = s;
        if (r < TB_NCBF && -s > slack) slack = -s;
    }
    out[TB_OUT_SLACK] = slack;
    for (k = 0; k < TB_NPOW; ++k) {
        const double* v = raw + TB_RAW_VEL + k * TB_NU;
        double s = 0.0;
        for (j = 0; j < TB_NU; ++j) s += v[j] * (z[j] - unom[j]);
        out[TB_OUT_POWER + k] = s;
    }
}

TB_EXPORT int tb_filter_step(double* io) {
    double t0 = tb_now();
    const double* x = io;
    const double* p = io + TB_NX;
    const double* unom = io + TB_NX + TB_NP;
    double* out = io + TB_OUT;
    double* mem = io + TB_MEM;
    const double* dat = io + TB_DAT;
    const double* tb_D = dat + TB_DAT_D;
    const double* tb_brow = dat + TB_DAT_BROW;
    const double* tb_bnorm = dat + TB_DAT_BNORM;
    const double* tb_bval = io + TB_PAR + TB_PAR_B;
    const double* tb_umin = dat + TB_DAT_UMIN;
    const double* tb_umax = dat + TB_DAT_UMAX;
    const double rho_is = dat[TB_DAT_RHOIS];
    const double dmax = dat[TB_DAT_DMAX];
    double raw[TB_NRAW + 1];
    const casadi_real* arg[TB_SZ_ARG + 1];
    casadi_real* res[TB_SZ_RES + 1];
    casadi_int iw[TB_SZ_IW + 1];
    casadi_real w[TB_SZ_W + 1];
    double zs[TB_NZ], z[TB_NZ], y[TB_NV];
    double C[TB_NC][TB_NV], d[TB_NC];
    int valid[TB_NC];
    int r, j, t, k, status, policy = 0, finite = 1, const_viol = 0, viol = 0, tier_done = 0;
    unsigned long long mask = 0;
    double relaxed = 0.0;

    arg[0] = x;
    arg[1] = p;
    arg[2] = io + TB_PAR;
    res[0] = raw;
    tbf_rows(arg, res, iw, w, 0);
    (void)rho_is;
    (void)tb_bval;
    (void)tb_brow;
    (void)tb_bnorm;

    for (j = 0; j < TB_NU; ++j) zs[j] = unom[j];
    for (j = TB_NU; j < TB_NZ; ++j) zs[j] = 0.0;
    for (t = 0; t < TB_NV; ++t) y[t] = 0.0;

    /* 2. normal form */
    for (r = 0; r < TB_NR; ++r) {
        const double* g = raw + TB_RAW_G + r * TB_NZ;
        double gd[TB_NZ];
        double nrm = 0.0, gn = 0.0, gz = 0.0, rd;
        for (t = 0; t < TB_NZ; ++t) {
            double s = 0.0;
            for (j = 0; j < TB_NZ; ++j) s += g[j] * tb_D[j * TB_NZ + t];
            gd[t] = s;
            nrm += s * s;
            gn += g[t] * g[t];
            gz += g[t] * zs[t];
        }
        nrm = sqrt(nrm);
        rd = raw[TB_RAW_B + r] - gz;
        if (!isfinite(rd) || !isfinite(nrm)) finite = 0;
        if (nrm > TB_ZERO_ROW_TOL * (1.0 + sqrt(gn) * dmax)) {
            for (t = 0; t < TB_NZ; ++t) C[r][t] = gd[t] / nrm;
            d[r] = rd / nrm;
            valid[r] = 1;
        } else {
            for (t = 0; t < TB_NZ; ++t) C[r][t] = 0.0;
            d[r] = rd;
            valid[r] = 0;
            if (rd > TB_PRIMAL_TOL) const_viol = 1;
        }
        for (t = TB_NZ; t < TB_NV; ++t) C[r][t] = 0.0;
    }
#if TB_NB > 0
    for (k = 0; k < TB_NB; ++k) {
        int i = TB_NR + k;
        for (t = 0; t < TB_NZ; ++t) C[i][t] = tb_brow[k * TB_NZ + t];
        for (t = TB_NZ; t < TB_NV; ++t) C[i][t] = 0.0;
        d[i] = tb_bsign[k] * (tb_bval[k] - zs[tb_bvar[k]]) / tb_bnorm[k];
        valid[i] = 1;
        if (!isfinite(d[i])) finite = 0;
    }
#endif

    /* 3. solve */
    if (!finite) {
        status = 3;
    } else if (const_viol) {
        status = 2;
    } else {
        for (k = 0; k < TB_NC; ++k)
            if (valid[k] && d[k] > TB_PRIMAL_TOL) viol = 1;
        if (!viol) {
            status = 0;
        } else {
            double sc = tb_scale(d, valid);
#if TB_BACKEND == 0
            status = tb_closed_form(C, d, valid, y, &mask) ? 1 : 2;
#elif TB_BACKEND == 2
            status = tb_tiers(C, d, valid, y, &mask, &relaxed);
            tier_done = 1;
#else
            status = tb_enum(TB_NZ, C, d, valid, tb_sub, TB_SUB_LEN, mem + 0, y, &mask) ? 1 : 2;
#endif
            for (t = 0; t < TB_NV; ++t) y[t] *= sc;
            for (k = 0; k < TB_NC; ++k) d[k] *= sc;
        }
    }

    /* 4. policy */
    if (status >= 2) {
        int done = 0;
#if TB_BACKEND == 2 && TB_POLICY == 1
        if (status == 2 && tier_done) {
            policy = 1;  /* the hard tier relaxed by the tiered projection itself */
            done = 1;
        }
#endif
#if TB_POLICY == 1 && TB_BACKEND != 2
        if (status == 2) {
            for (r = 0; r < TB_NCBF; ++r) {
                double nrm = 0.0;
                C[r][TB_NZ + r] = rho_is;
                for (t = 0; t < TB_NV; ++t) nrm += C[r][t] * C[r][t];
                nrm = sqrt(nrm);
                for (t = 0; t < TB_NV; ++t) C[r][t] /= nrm;
                d[r] /= nrm;
                valid[r] = 1;
            }
            {
                double sc = tb_scale(d, valid);
                if (tb_enum(TB_NV, C, d, valid, tb_sub_aug, TB_SUB_AUG_LEN, mem + 1, y, &mask)) {
                    policy = 1;
                    done = 1;
                }
                for (t = 0; t < TB_NV; ++t) y[t] *= sc;
            }
        }
#endif
        if (!done) {
            /* clipped nominal (also the placeholder for a Python backup controller, applied by the caller) */
            policy = TB_POLICY == 3 ? 3 : 2;
            mask = 0;
            for (j = 0; j < TB_NU; ++j) {
                double v = unom[j];
                if (v < tb_umin[j]) v = tb_umin[j];
                if (v > tb_umax[j]) v = tb_umax[j];
                z[j] = v;
            }
            for (j = TB_NU; j < TB_NZ; ++j) z[j] = 0.0;
#if TB_POLICY == 3 && TB_CBACKUP
            /* the backup law, generated from its expression with the rows */
            arg[0] = x;
            arg[1] = p;
            arg[2] = io + TB_PAR;
            res[0] = z;
            tbf_backup(arg, res, iw, w, 0);
#endif
            for (r = TB_NCBF; r < TB_NR; ++r) {
                /* make each CLF row hold with its own slack */
                const double* g = raw + TB_RAW_G + r * TB_NZ;
                double s = raw[TB_RAW_B + r];
                for (j = 0; j < TB_NU; ++j) s -= g[j] * z[j];
                if (isfinite(s)) z[tb_slack_col[r]] = s;
            }
        }
        if (done) {
            for (j = 0; j < TB_NZ; ++j) {
                double s = zs[j];
                for (t = 0; t < TB_NZ; ++t) s += tb_D[j * TB_NZ + t] * y[t];
                z[j] = s;
            }
        }
    } else if (status == 0) {
        for (j = 0; j < TB_NZ; ++j) z[j] = zs[j];
    } else {
        for (j = 0; j < TB_NZ; ++j) {
            double s = zs[j];
            for (t = 0; t < TB_NZ; ++t) s += tb_D[j * TB_NZ + t] * y[t];
            z[j] = s;
        }
    }

    /* 5. outputs */
    {
        double moved = tb_clip(z, tb_umin, tb_umax);
#if TB_POLICY == 3 && TB_CBACKUP
        if (policy == 3) {
            for (r = TB_NCBF; r < TB_NR; ++r) { /* the CLF rows of the command actually applied */
                const double* g = raw + TB_RAW_G + r * TB_NZ;
                double s = raw[TB_RAW_B + r];
                for (j = 0; j < TB_NU; ++j) s -= g[j] * z[j];
                if (isfinite(s)) z[tb_slack_col[r]] = s;
            }
        }
#endif
        tb_signals(raw, unom, z, status, policy, mask, out);
        out[TB_OUT_CLIP] = moved;
    }
#if TB_BACKEND == 2
    out[TB_OUT_RELAXED] = relaxed;
#endif
    (void)tier_done;
    (void)relaxed;
    out[TB_OUT_TIME] = tb_now() - t0;
    return status;
}

/* Recompute the signals for a command written by the caller into the output u
 * (a backup controller, clipped to the hard input bounds, or a bypassed filter's
 * nominal, left as it is): CLF slacks are set so that each CLF row holds. */
TB_EXPORT void tb_filter_resignal(double* io) {
    double t0 = tb_now();
    const double* x = io;
    const double* p = io + TB_NX;
    const double* unom = io + TB_NX + TB_NP;
    double* out = io + TB_OUT;
    double raw[TB_NRAW + 1];
    const casadi_real* arg[TB_SZ_ARG + 1];
    casadi_real* res[TB_SZ_RES + 1];
    casadi_int iw[TB_SZ_IW + 1];
    casadi_real w[TB_SZ_W + 1];
    double z[TB_NZ];
    double moved = 0.0;
    int r, j;
    arg[0] = x;
    arg[1] = p;
    arg[2] = io + TB_PAR;
    res[0] = raw;
    tbf_rows(arg, res, iw, w, 0);
    for (j = 0; j < TB_NU; ++j) z[j] = out[TB_OUT_U + j];
    if (out[TB_OUT_POLICY] == 3.0) moved = tb_clip(z, io + TB_DAT + TB_DAT_UMIN, io + TB_DAT + TB_DAT_UMAX);
    for (j = TB_NU; j < TB_NZ; ++j) z[j] = 0.0;
    for (r = TB_NCBF; r < TB_NR; ++r) {
        const double* g = raw + TB_RAW_G + r * TB_NZ;
        double s = raw[TB_RAW_B + r];
        for (j = 0; j < TB_NU; ++j) s -= g[j] * z[j];
        if (isfinite(s)) z[tb_slack_col[r]] = s;
    }
    tb_signals(raw, unom, z, (int)out[TB_OUT_STATUS], (int)out[TB_OUT_POLICY], 0ULL, out);
    out[TB_OUT_CLIP] = moved;
#if TB_BACKEND == 2
    out[TB_OUT_RELAXED] = 0.0;  /* a command chosen by the caller: no tier was given up by the filter */
#endif
    out[TB_OUT_TIME] += tb_now() - t0;
}
