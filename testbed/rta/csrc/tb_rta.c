/* One step of a run-time assurance filter: escape predictions, the best one kept, the pilot blended with it.
 *
 * Appended by testbed.rta.engine after the TBR_* #defines (sizes, switches, constants), the backup table
 * tbr_backups (TBR_NB rows of TBR_NBF numbers, Backup.constants order), and, when present, the terrain grid
 * tbr_dem (TBR_DEM_*) and the geofence tables tbr_fz / tbr_fe (TBR_NZ zones, TBR_NE edges).
 * The same arithmetic, in the same order, as RTAFilter.python_step in testbed/rta/engine.py (the Python
 * reference) and testbed/rta/model.py (design model, backups, shaper).
 *
 * Buffer io: [inputs (TBR_NIN) | outputs (TBR_NOUT) | state (TBR_NST) | state after this step (TBR_NST) | h].
 * Inputs: lat, lon, h, V, gamma, chi, phi, nz, p, n_cmd_nom, p_cmd_nom, then per other aircraft
 * lat, lon, h, V, gamma, chi, phi, nz, p, age, intent (TBR_NTF numbers).  State: c_n, v_n, c_p, v_p (the shaped command and its rate),
 * lock, status, episodes,
 * un_prev, up_prev, has_prev, phase (steps since the last prediction), then the held hb, tb, jb (TBR_NB each:
 * predictions run every TBR_EVERY-th step).  tbx_eval computes the outputs and the next state; tbx_advance commits it.
 */
#include <math.h>
#include <string.h>
#include <time.h>

#define TBR_NX 8
#define TBR_NBF 11
#define TBR_NST (11 + 3 * TBR_NB)
#define TBR_G 32.174
#define TBR_FT 0.3048
#define TBR_PI 3.14159265358979323846
#define TBR_OUT TBR_NIN
#define TBR_ST (TBR_NIN + TBR_NOUT)
#define TBR_NEXT (TBR_ST + TBR_NST)
#define TBR_H (TBR_NEXT + TBR_NST)

static double tbr_now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double tbr_sat(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static double tbr_wrap(double a) { return a - 2.0 * TBR_PI * floor((a + TBR_PI) / (2.0 * TBR_PI)); }

static double tbr_smin(const double* v, int n, double k) {
    double m = v[0], s = 0.0;
    int i;
    for (i = 1; i < n; ++i) if (v[i] < m) m = v[i];
    if (n == 1) return m;
    for (i = 0; i < n; ++i) s += exp(-k * (v[i] - m));
    return m - log(s) / k;
}

static double tbr_smax(const double* v, int n, double k) {
    double m = v[0], s = 0.0;
    int i;
    for (i = 1; i < n; ++i) if (v[i] > m) m = v[i];
    if (n == 1) return m;
    for (i = 0; i < n; ++i) s += exp(k * (v[i] - m));
    return m + (log(s) - log((double)n)) / k;
}

#if TBR_TERRAIN
static double tbr_elev(double north, double east) {
    double fi = tbr_sat((north - TBR_DEM_N0) / TBR_DEM_STEP, 0.0, TBR_DEM_NI - 1.0);
    double fj = tbr_sat((east - TBR_DEM_E0) / TBR_DEM_STEP, 0.0, TBR_DEM_NJ - 1.0);
    int i = (int)fi, j = (int)fj;
    double a, b;
    const double *r0, *r1;
    if (i > TBR_DEM_NI - 2) i = TBR_DEM_NI - 2;
    if (j > TBR_DEM_NJ - 2) j = TBR_DEM_NJ - 2;
    a = fi - i;
    b = fj - j;
    r0 = tbr_dem + i * TBR_DEM_NJ;
    r1 = r0 + TBR_DEM_NJ;
    return (1 - a) * ((1 - b) * r0[j] + b * r0[j + 1]) + a * ((1 - b) * r1[j] + b * r1[j + 1]);
}
#endif

#if TBR_FENCE
/* composed geofence barrier [ft] (testbed.rta.fence.Fence.margin); R [ft]: of an orbit centred here */
static double tbr_fence(double north, double east, double h, double R) {
    double per[TBR_NZ], vals[TBR_NE + 2];
    int z, i, nv;
    for (z = 0; z < TBR_NZ; ++z) {
        const double* zr = tbr_fz + 5 * z;
        int first = (int)zr[1], ne = (int)zr[2];
        int keep_in = zr[0] > 0.0;
        nv = 0;
        for (i = 0; i < ne; ++i) {
            const double* e = tbr_fe + 3 * (first + i);
            double d = (e[0] * north + e[1] * east + e[2]) / TBR_FT;
            vals[nv++] = keep_in ? d - R : -d - R;
        }
        if (isfinite(zr[3])) vals[nv++] = TBR_FBAND * (keep_in ? h - zr[3] : zr[3] - h);
        if (isfinite(zr[4])) vals[nv++] = TBR_FBAND * (keep_in ? zr[4] - h : h - zr[4]);
        per[z] = keep_in ? tbr_smin(vals, nv, TBR_FKAPPA) : tbr_smax(vals, nv, TBR_FKAPPA);
    }
    return tbr_smin(per, TBR_NZ, TBR_FKAPPA) - TBR_FMARGIN;
}
#endif

/* target command (n_t, p_t) of backup row b at state x (testbed.rta.model.backup_command) */
static void tbr_cmd(const double* b, const double* x, double h0, double cg, double cphi, double* nt, double* pt) {
    double bank = b[0], n_pull = b[1], gam_t = b[2], hold = b[3], k_phi = b[4], p_max = b[5], window = b[6];
    double k_gam = b[7], k_h = b[8], gam_max = b[9], n_low = b[10];
    double h = x[2], V = x[3], gam = x[4], phi = x[6];
    double e = tbr_wrap(bank - phi), p_t, n_g, w, n_t;
    p_t = tbr_sat(k_phi * e, -p_max, p_max);
    if (hold != 0.0) gam_t = tbr_sat(k_h * (h0 - h) / V, -gam_max, gam_max);
    double sy = TBR_CY * V * sin(phi);
    n_g = (cg - sy * sin(phi) + k_gam * V / TBR_G * (gam_t - gam)) / (cphi > 0.25 ? cphi : 0.25);
    w = tbr_sat(1.0 - fabs(e) / window, 0.0, 1.0);
    n_t = (1.0 - w) + w * tbr_sat(n_g, n_low, n_pull);
    *nt = tbr_sat(n_t, TBR_NMIN, TBR_NMAX);
    *pt = tbr_sat(p_t, -TBR_PMAX, TBR_PMAX);
}

static void tbr_rhs(const double* x, const double* s, const double* b, double h0, double* dx, double* ds) {
    double V = x[3], gam = x[4], chi = x[5], phi = x[6], n = x[7];
    double nt, pt, sgam, cg, schi, cchi, sphi, cphi, cgc, gv, sy;
    sgam = sin(gam); cg = cos(gam);
    schi = sin(chi); cchi = cos(chi);
    sphi = sin(phi); cphi = cos(phi);
    tbr_cmd(b, x, h0, cg, cphi, &nt, &pt);
    cgc = cg > 0.1 ? cg : 0.1;
    gv = TBR_G / V;
    dx[0] = TBR_FT * V * cg * cchi;
    dx[1] = TBR_FT * V * cg * schi;
    dx[2] = V * sgam;
    dx[3] = -TBR_G * sgam - TBR_KI * (n * n - 1.0);
    sy = TBR_CY * V * sphi;
    dx[4] = gv * (n * cphi + sy * sphi - cg);
    dx[5] = gv * (n * sphi - sy * cphi) / cgc;
    dx[6] = s[2];
    dx[7] = (s[0] - n) / TBR_TAUN;
    ds[0] = s[1];
    ds[1] = TBR_KV * (tbr_sat(TBR_KC * (nt - s[0]), -TBR_NRATE, TBR_NRATE) - s[1]);
    ds[2] = s[3];
    ds[3] = TBR_KV * (tbr_sat(TBR_KC * (pt - s[2]), -TBR_PRATE, TBR_PRATE) - s[3]);
}

static void tbr_rk4(double* x, double* s, const double* b, double h0, double dt) {
    double k1x[TBR_NX], k2x[TBR_NX], k3x[TBR_NX], k4x[TBR_NX], k1s[4], k2s[4], k3s[4], k4s[4];
    double xt[TBR_NX], st[4], c = dt / 6.0;
    int i;
    tbr_rhs(x, s, b, h0, k1x, k1s);
    for (i = 0; i < TBR_NX; ++i) xt[i] = x[i] + 0.5 * dt * k1x[i];
    for (i = 0; i < 4; ++i) st[i] = s[i] + 0.5 * dt * k1s[i];
    tbr_rhs(xt, st, b, h0, k2x, k2s);
    for (i = 0; i < TBR_NX; ++i) xt[i] = x[i] + 0.5 * dt * k2x[i];
    for (i = 0; i < 4; ++i) st[i] = s[i] + 0.5 * dt * k2s[i];
    tbr_rhs(xt, st, b, h0, k3x, k3s);
    for (i = 0; i < TBR_NX; ++i) xt[i] = x[i] + dt * k3x[i];
    for (i = 0; i < 4; ++i) st[i] = s[i] + dt * k3s[i];
    tbr_rhs(xt, st, b, h0, k4x, k4s);
    for (i = 0; i < TBR_NX; ++i) x[i] = x[i] + c * (k1x[i] + 2.0 * k2x[i] + 2.0 * k3x[i] + k4x[i]);
    for (i = 0; i < 4; ++i) s[i] = s[i] + c * (k1s[i] + 2.0 * k2s[i] + 2.0 * k3s[i] + k4s[i]);
}

/* one RK4 step of one shaper channel towards a held target (testbed.rta.model.shaper_step) */
static void tbr_shape(double* d, double* v, double target, double rate, double h) {
    double c0 = *d, w0 = *v, a1, b1, a2, b2, a3, b3, a4, b4;
    a1 = w0; b1 = TBR_KV * (tbr_sat(TBR_KC * (target - c0), -rate, rate) - w0);
    a2 = w0 + 0.5 * h * b1; b2 = TBR_KV * (tbr_sat(TBR_KC * (target - (c0 + 0.5 * h * a1)), -rate, rate) - a2);
    a3 = w0 + 0.5 * h * b2; b3 = TBR_KV * (tbr_sat(TBR_KC * (target - (c0 + 0.5 * h * a2)), -rate, rate) - a3);
    a4 = w0 + h * b3; b4 = TBR_KV * (tbr_sat(TBR_KC * (target - (c0 + h * a3)), -rate, rate) - a4);
    *d = c0 + h / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4);
    *v = w0 + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4);
}

#if TBR_NT > 0
static double tbr_path[TBR_NT][TBR_N + 1][3];
#endif

static void tbr_state_of(const double* u, double* x) {
    int i;
    x[0] = (u[0] - TBR_LAT0) * TBR_KN;
    x[1] = (u[1] - TBR_LON0) * TBR_KE;
    for (i = 2; i < TBR_NX; ++i) x[i] = u[i];
    if (x[3] < 100.0) x[3] = 100.0;
}

/* safety margin [ft] at position (n, e, h); the other aircraft between their nodes k-1 and k at fraction f;
 * (on, oe, oh): this aircraft's displacement over the segment (the time-to-collision barrier) */
static double tbr_value(double n, double e, double h, int k, double f, double on, double oe, double oh) {
    double terms[3];
    int nt = 0;
#if TBR_TERRAIN
    terms[nt++] = h - tbr_elev(n, e) - TBR_FLOOR;
#endif
#if TBR_FENCE
    terms[nt++] = tbr_fence(n, e, h, 0.0);
#endif
#if TBR_NT > 0
    {
        double seps[TBR_NT];
        int j;
        for (j = 0; j < TBR_NT; ++j) {
            const double* a = tbr_path[j][k > 0 ? k - 1 : 0];
            const double* b = tbr_path[j][k];
            double qn = a[0] + f * (b[0] - a[0]), qe = a[1] + f * (b[1] - a[1]), qh = a[2] + f * (b[2] - a[2]);
            double dn = (n - qn) / TBR_FT, de = (e - qe) / TBR_FT, dh = h - qh;
            double d = sqrt(dn * dn + de * de + dh * dh);
            seps[j] = d - TBR_RADIUS;
#if TBR_TTC
            if (k > 0 && d > 1e-9) {
                double wn = on - (b[0] - a[0]), we = oe - (b[1] - a[1]), wh = oh - (b[2] - a[2]);
                double closing = -((dn * (wn / TBR_FT) + de * (we / TBR_FT) + dh * wh) / TBR_DT) / d;
                if (closing > 0.0) seps[j] -= TBR_TTCS * closing;
            }
#endif
        }
        terms[nt++] = tbr_smin(seps, TBR_NT, TBR_KAPPA);
    }
#endif
    (void)k;
    (void)f;
    (void)on;
    (void)oe;
    (void)oh;
    return nt == 1 ? terms[0] : tbr_smin(terms, nt, TBR_KAPPA);
}

#if TBR_NT > 0
/* turn rate of an aircraft in state x at cg = cos(gamma): g nz sin(phi) / (V cos(gamma)), cos(gamma) kept above 0.1 */
static double tbr_turn_rate(const double* x, double cg) {
    return TBR_G / x[3] * x[7] * sin(x[6]) / (cg > 0.1 ? cg : 0.1);
}

/* every other aircraft's predicted path (full) or only its present position (between predictions) */
static void tbr_traffic(const double* io, int full) {
    int j, k;
    for (j = 0; j < TBR_NT; ++j) {
        const double* u = io + 11 + TBR_NTF * j;
        int intent = (tbr_coop[j] && u[10] >= 0.0 && u[10] < TBR_NB) ? (int)u[10] : -1;
        double x[TBR_NX], age = u[9] > 0.0 ? u[9] : 0.0;
        int k_age = (int)ceil(age / 0.1 - 1e-9);
        tbr_state_of(u, x);
        if (k_age > 0) {
            double hh = age / k_age;
            for (k = 0; k < k_age; ++k) {
                double cg = cos(x[4]);
                double chid = tbr_turn_rate(x, cg);
                x[0] += hh * TBR_FT * x[3] * cg * cos(x[5]);
                x[1] += hh * TBR_FT * x[3] * cg * sin(x[5]);
                x[2] += hh * x[3] * sin(x[4]);
                x[5] += hh * chid;
            }
        }
        tbr_path[j][0][0] = x[0]; tbr_path[j][0][1] = x[1]; tbr_path[j][0][2] = x[2];
        if (!full) continue;
        if (intent >= 0) {
            const double* row = tbr_backups + TBR_NBF * intent;
            double s[4], h0 = row[3] == 2.0 ? row[2] : x[2];
            s[0] = x[7]; s[1] = 0.0; s[2] = u[8]; s[3] = 0.0;
            for (k = 1; k <= TBR_N; ++k) {
                tbr_rk4(x, s, row, h0, TBR_DT);
                tbr_path[j][k][0] = x[0]; tbr_path[j][k][1] = x[1]; tbr_path[j][k][2] = x[2];
            }
        } else {
            double cg = cos(x[4]);
            double vh = x[3] * sin(x[4]);
#if TBR_TURN
            double w = tbr_turn_rate(x, cg);
#else
            double w = 0.0;
#endif
            if (fabs(w) > 1e-6) {
                double r = TBR_FT * x[3] * cg / w, c0 = cos(x[5]), s0 = sin(x[5]);
                for (k = 1; k <= TBR_N; ++k) {
                    double t = k * TBR_DT;
                    tbr_path[j][k][0] = x[0] + r * (sin(x[5] + w * t) - s0);
                    tbr_path[j][k][1] = x[1] - r * (cos(x[5] + w * t) - c0);
                    tbr_path[j][k][2] = x[2] + vh * t;
                }
            } else {
                double vn = TBR_FT * x[3] * cg * cos(x[5]), ve = TBR_FT * x[3] * cg * sin(x[5]);
                for (k = 1; k <= TBR_N; ++k) {
                    double t = k * TBR_DT;
                    tbr_path[j][k][0] = x[0] + vn * t; tbr_path[j][k][1] = x[1] + ve * t; tbr_path[j][k][2] = x[2] + vh * t;
                }
            }
        }
    }
}
#endif

static void tbr_predict(const double* x0, const double* s0, int b, double* hmin_out, double* tcrit_out,
                        double* hend_out) {
    const double* row = tbr_backups + TBR_NBF * b;
    double x[TBR_NX], xp[3], s[4], h0 = row[3] == 2.0 ? row[2] : x0[2], hmin, tmin = 0.0, v = 0.0, hend;
    int k, j;
    memcpy(x, x0, sizeof(x));
    memcpy(s, s0, sizeof(s));
    hmin = tbr_value(x[0], x[1], x[2], 0, 0.0, 0.0, 0.0, 0.0);
    for (k = 1; k <= TBR_N; ++k) {
        xp[0] = x[0]; xp[1] = x[1]; xp[2] = x[2];
        tbr_rk4(x, s, row, h0, TBR_DT);
        for (j = 1; j <= TBR_SUB; ++j) {
            double f = (double)j / TBR_SUB;
            v = tbr_value(xp[0] + f * (x[0] - xp[0]), xp[1] + f * (x[1] - xp[1]), xp[2] + f * (x[2] - xp[2]), k, f,
                          x[0] - xp[0], x[1] - xp[1], x[2] - xp[2]);
            if (v < hmin) { hmin = v; tmin = (k - 1 + f) * TBR_DT; }
        }
    }
    hend = v;
#if TBR_FENCE && TBR_ORBIT
    if (fabs(x[6]) > 5.0 * TBR_PI / 180.0) {
        double cgm = cos(x[4]);
        double sk = cgm - TBR_CY * x[3];
        double R = TBR_RFAC * x[3] * x[3] * (cgm * cgm) / (TBR_G * tan(fabs(x[6]))) * (cgm / (sk > 0.05 ? sk : 0.05));
        double sg = x[6] > 0 ? 1.0 : -1.0;
        double cn = x[0] - sg * R * TBR_FT * sin(x[5]), ce = x[1] + sg * R * TBR_FT * cos(x[5]);
        v = tbr_fence(cn, ce, x[2], R);
        if (v < hmin) { hmin = v; tmin = TBR_N * TBR_DT; }
        if (v < hend) hend = v;
    }
#endif
    *hmin_out = hmin;
    *tcrit_out = tmin;
    *hend_out = hend;
}

static double tbr_ramp(double h) {
    double s = (h - TBR_HFULL) / (TBR_HON - TBR_HFULL);
    if (s <= 0.0) return 0.0;
    if (s >= 1.0) return 1.0;
    return s * s * (3.0 - 2.0 * s);
}

static void tbr_step(double* io) {
    double t0 = tbr_now();
    const double* st = io + TBR_ST;
    double* nx = io + TBR_NEXT;
    double* out = io + TBR_OUT;
    double c_n = st[0], v_n = st[1], c_p = st[2], v_p = st[3], lock = st[4], st_prev = st[5], episodes = st[6];
    double x0[TBR_NX], s0[4], hb[TBR_NB], tb[TBR_NB], he[TBR_NB], jb[TBR_NB], un = io[9], up = io[10], rate_n, rate_p, lam, nt, pt;
    double yn_raw, yp_raw, yn, yp, clip, margin;
    int b, best, i, status;
    tbr_state_of(io, x0);
    rate_n = st[9] != 0.0 ? (un - st[7]) / TBR_STEP : 0.0;
    rate_p = st[9] != 0.0 ? (up - st[8]) / TBR_STEP : 0.0;
    if (st_prev == 0.0) { c_n = un; v_n = rate_n; c_p = up; v_p = rate_p; }
    s0[0] = c_n; s0[1] = v_n; s0[2] = c_p; s0[3] = v_p;
#if TBR_NT > 0
    tbr_traffic(io, st[10] == 0.0);
#endif
    if (st[10] == 0.0) {
        for (i = 0; i < TBR_NB; ++i) {
            tbr_predict(x0, s0, i, hb + i, tb + i, he + i);
            jb[i] = hb[i] + TBR_EPS * he[i];
        }
    } else { /* between predictions: the clearances of the last one */
        for (i = 0; i < TBR_NB; ++i) {
            hb[i] = st[11 + i]; tb[i] = st[11 + TBR_NB + i]; jb[i] = st[11 + 2 * TBR_NB + i];
        }
    }
    best = 0;
    for (i = 1; i < TBR_NB; ++i) if (jb[i] > jb[best]) best = i;
    if (st_prev != 0.0 && lock >= 0.0) {
        b = (int)lock;
        if (jb[best] > jb[b] + TBR_SWITCH) b = best;
    } else {
        b = best;
    }
    lam = tbr_ramp(hb[b]);
    if (lam == 1.0 && st_prev == 0.0) {
        yn_raw = un; yp_raw = up; status = 0;
    } else {
#if TBR_HANDBACK
        if (lam == 1.0) { /* handing back: the deviation from the pilot's command decays on top of his command */
            double cn_new = un + TBR_HBA * (c_n - st[7]), cp_new = up + TBR_HBA * (c_p - st[8]);
            v_n = (cn_new - c_n) / TBR_STEP; v_p = (cp_new - c_p) / TBR_STEP;
            c_n = cn_new; c_p = cp_new;
        } else
#endif
        {
            const double* row = tbr_backups + TBR_NBF * b;
            tbr_cmd(row, x0, row[3] == 2.0 ? row[2] : x0[2], cos(x0[4]), cos(x0[6]), &nt, &pt);
            tbr_shape(&c_n, &v_n, lam * un + (1.0 - lam) * nt, TBR_NRATE, TBR_STEP);
            tbr_shape(&c_p, &v_p, lam * up + (1.0 - lam) * pt, TBR_PRATE, TBR_STEP);
        }
        if (lam == 1.0 && fabs(c_n - un) < TBR_SNAPN && fabs(c_p - up) < TBR_SNAPP
            && fabs(v_n - rate_n) < 10 * TBR_SNAPN && fabs(v_p - rate_p) < 10 * TBR_SNAPP) {
            yn_raw = un; yp_raw = up; status = 0; /* the hand-back */
        } else {
            yn_raw = c_n; yp_raw = c_p; status = hb[b] < 0.0 ? 2 : 1;
        }
    }
    yn = tbr_sat(yn_raw, TBR_NMIN, TBR_NMAX);
    yp = tbr_sat(yp_raw, -TBR_PMAX, TBR_PMAX);
    clip = fabs(yn - yn_raw) > fabs(yp - yp_raw) ? fabs(yn - yn_raw) : fabs(yp - yp_raw);
    if (status == 0 && clip > 0.0) status = 1; /* the command box changed the pilot's command: the filter acts */
    if (status != 0 && st_prev == 0.0) episodes += 1.0;
    margin = tbr_value(x0[0], x0[1], x0[2], 0, 0.0, 0.0, 0.0, 0.0);
    out[0] = yn; out[1] = yp; out[2] = un; out[3] = up; out[4] = (double)status; out[5] = status == 2 ? 3.0 : 0.0;
    out[6] = hb[b]; out[7] = lam; out[8] = (double)b;
    for (i = 0; i < TBR_NB; ++i) out[9 + i] = hb[i];
    out[9 + TBR_NB] = margin;
    out[10 + TBR_NB] = tb[b];
    out[11 + TBR_NB] = episodes;
    out[12 + TBR_NB] = clip;
    nx[0] = c_n; nx[1] = v_n; nx[2] = c_p; nx[3] = v_p; nx[4] = status != 0 ? (double)b : -1.0;
    nx[5] = (double)status; nx[6] = episodes; nx[7] = un; nx[8] = up; nx[9] = 1.0;
    nx[10] = (double)(((int)st[10] + 1) % TBR_EVERY);
    for (i = 0; i < TBR_NB; ++i) {
        nx[11 + i] = hb[i]; nx[11 + TBR_NB + i] = tb[i]; nx[11 + 2 * TBR_NB + i] = jb[i];
    }
    out[13 + TBR_NB] = tbr_now() - t0;
}

/* ---- the C-form contract (testbed.native.cform) ---- */
TB_EXPORT void tbx_reset(double* io) {
    double* st = io + TBR_ST;
    int i;
    for (i = 0; i < 2 * TBR_NST; ++i) st[i] = 0.0;
    st[4] = -1.0;
    io[TBR_H] = TBR_STEP;
}

TB_EXPORT int tbx_prepare(double* io, char* msg, int n) {
    (void)io;
    (void)msg;
    (void)n;
    return 0;
}

TB_EXPORT int tbx_eval(double* io) {
    tbr_step(io);
    return 0;
}

TB_EXPORT int tbx_advance(double* io) {
    if (fabs(io[TBR_H] - TBR_STEP) > 1e-9 * TBR_STEP) return 1; /* the shaper was integrated over TBR_STEP */
    memcpy(io + TBR_ST, io + TBR_NEXT, sizeof(double) * TBR_NST);
    return 0;
}
