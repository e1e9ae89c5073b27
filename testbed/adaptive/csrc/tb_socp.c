/*
 * tb_socp.c - a compact primal-dual interior-point method for small second-order cone programs
 *
 *     minimize c'x   subject to   G x + s = h,   s in K = R+^{NL} x Q^{q1} x ... x Q^{qk}
 *
 * (Q^q = {(t, y) in R x R^{q-1}: t >= |y|}), sized for the robust reference filter of
 * testbed.adaptive.reference_filters.socp: a handful of variables, one to three linear rows, two cones.
 *
 * Method (Vandenberghe, "The CVXOPT linear and quadratic cone program solvers", 2010: the conelp algorithm;
 * Domahidi, Chu, Boyd, "ECOS: an SOCP solver for embedded systems", ECC 2013):
 *  - the homogeneous self-dual embedding: iterates (x, s, z, tau, kappa) with G x + s = h tau, G'z + c tau = 0,
 *    kappa = -c'x - h'z at the limit, the solution (x, s, z) / tau.  It needs no feasible start and no bound on
 *    the solution's size (a filter solution can be 1e4 away from the start when the robust row is nearly
 *    degenerate); a vanishing tau with a growing kappa is a certificate of infeasibility;
 *  - Nesterov-Todd scaling W and Mehrotra's predictor-corrector; a factor per iteration, three solves with it (the
 *    tau column, the predictor, the corrector);
 *  - the Newton system G'dz = r1, G dx - W^2 dz = r2 in its scaled form (u = W dz):  W^-1 G dx - u = W^-1 r2,
 *    (W^-1 G)'u = r1, solved with a thin QR factor of W^-1 G by Householder reflections (a least-squares solve:
 *    the error grows with the condition of W^-1 G, not with its square as in the normal equations G'W^-2 G);
 *    near the solution, where W grows ill-conditioned, the corrector is refined on the unscaled system until its
 *    residual reaches the rounding level or stops falling; ds from the primal row, so that the primal residual
 *    falls by exactly the step taken;
 *  - cone quantities near the boundary from (u0 - |u1|)(u0 + |u1|), never u0^2 - |u1|^2, and the step to the
 *    cone boundary from the Lorentz transformation that maps the iterate to the cone's axis.
 * No allocation, no global state.  The best iterate is kept: when rounding stops the progress it is returned,
 * "almost solved" if it meets a reduced tolerance.
 *
 * Written for this project from the published methods; it shares no code with any solver.
 *
 * The including file defines SOCP_NX (variables), SOCP_NL (linear rows), SOCP_NC (cones), SOCP_QMAX
 * (largest cone dimension), SOCP_NS (total rows = NL + sum of cone dimensions).
 */
#include <math.h>
#include <string.h>

typedef struct {
    double x[SOCP_NX], s[SOCP_NS], z[SOCP_NS];
    int iterations;
    int status; /* 0 solved, 3 almost solved (reduced tolerance, the iterates lost accuracy), 1 iteration limit,
                   2 numerical failure, 4 primal infeasible (z a certificate: G'z = 0, h'z < 0), 5 dual infeasible
                   (x a certificate: G x + s = 0, c'x < 0) */
    double pcost, dcost, pres, dres;
} socp_result;

/* NT scaling of the cone part: per cone W = beta (2 w w' - J) (symmetric, w'Jw = 1, W z = W^-1 s), and the
   linear part w = sqrt(s/z) */
typedef struct {
    double lw[SOCP_NL + 1], ilw[SOCP_NL + 1]; /* and their reciprocals: W^-1 without divisions */
    double beta[SOCP_NC + 1], ibeta[SOCP_NC + 1];
    double w[SOCP_NC + 1][SOCP_QMAX];
    double sn[SOCP_NC + 1], zn[SOCP_NC + 1]; /* sqrt(det) of the cones of s and z */
} socp_scaling;

/* u'Ju = u0^2 - |u1|^2 as (u0 - |u1|)(u0 + |u1|): exact to rounding near the cone boundary, where the difference
   of the squares cancels */
static double socp_det(const double* u, int q) {
    double n = 0.0;
    int i;
    for (i = 1; i < q; ++i) n += u[i] * u[i];
    n = sqrt(n);
    return (u[0] - n) * (u[0] + n);
}

/* y = W x (cone part: y = beta (2 w (w'x) - J x)), or W^-1 x (W^-1 = (1/beta) (2 J w w' J - J)) */
static void socp_apply_w(const socp_scaling* restrict sc, const int* restrict qdim, const double* restrict x,
                         double* restrict y, int inverse) {
    int k, i, o = SOCP_NL;
    if (inverse) {
        for (i = 0; i < SOCP_NL; ++i) y[i] = x[i] * sc->ilw[i];
        for (k = 0; k < SOCP_NC; ++k) {
            int q = qdim[k];
            const double* w = sc->w[k];
            double ib = sc->ibeta[k], wx = w[0] * x[o];
            for (i = 1; i < q; ++i) wx -= w[i] * x[o + i];
            y[o] = (2.0 * w[0] * wx - x[o]) * ib;
            for (i = 1; i < q; ++i) y[o + i] = (-2.0 * w[i] * wx + x[o + i]) * ib;
            o += q;
        }
    } else {
        for (i = 0; i < SOCP_NL; ++i) y[i] = x[i] * sc->lw[i];
        for (k = 0; k < SOCP_NC; ++k) {
            int q = qdim[k];
            const double* w = sc->w[k];
            double b = sc->beta[k], wx = 0.0;
            for (i = 0; i < q; ++i) wx += w[i] * x[o + i];
            y[o] = b * (2.0 * w[0] * wx - x[o]);
            for (i = 1; i < q; ++i) y[o + i] = b * (2.0 * w[i] * wx + x[o + i]);
            o += q;
        }
    }
}

/* Jordan product u o v, and its inverse (solve lam o x = r for x) */
static void socp_jprod(const int* qdim, const double* u, const double* v, double* out) {
    int k, i, o = SOCP_NL;
    for (i = 0; i < SOCP_NL; ++i) out[i] = u[i] * v[i];
    for (k = 0; k < SOCP_NC; ++k) {
        int q = qdim[k];
        double d = 0.0;
        for (i = 0; i < q; ++i) d += u[o + i] * v[o + i];
        out[o] = d;
        for (i = 1; i < q; ++i) out[o + i] = u[o] * v[o + i] + v[o] * u[o + i];
        o += q;
    }
}

static void socp_jdiv(const int* qdim, const double* lam, const double* r, double* x) {
    int k, i, o = SOCP_NL;
    for (i = 0; i < SOCP_NL; ++i) x[i] = r[i] / lam[i];
    for (k = 0; k < SOCP_NC; ++k) {
        int q = qdim[k];
        const double* l = lam + o;
        const double* rr = r + o;
        double idet = 1.0 / socp_det(l, q), il0 = 1.0 / l[0], lr = 0.0, f;
        /* lam o x = r:  x = (1/det) [ l0 r0 - l1'r1 ; (det/l0) r1 + ((l1'r1)/l0 - r0) l1 ] */
        for (i = 1; i < q; ++i) lr += l[i] * rr[i];
        x[o] = (l[0] * rr[0] - lr) * idet;
        f = (lr * il0 - rr[0]) * idet;
        for (i = 1; i < q; ++i) x[o + i] = rr[i] * il0 + f * l[i];
        o += q;
    }
}

/* The largest step a <= an / ad with u + a du in K (u strictly inside, jn[k] = sqrt(det u_k) of its cones), kept as
   the fraction an / ad (ad > 0: no division in the comparisons).  A cone's step: the Lorentz transformation L with
   L u = sqrt(det u) e maps the question to e + a rho in Q, rho = L du / sqrt(det u), so a <= 1 / (|rho1| - rho0);
   with n = sqrt(det u), w = n + u0, t = (du0 w - u1'du1) / (n w): rho0 = (u0 du0 - u1'du1) / n^2,
   |rho1| = |du1 - t u1| / n */
static void socp_max_step(const int* restrict qdim, const double* restrict u, const double* restrict du,
                          const double* restrict jn, double* an, double* ad) {
    int k, i, o = SOCP_NL;
    double n0 = *an, d0 = *ad;
    for (i = 0; i < SOCP_NL; ++i)
        if (u[i] * d0 < n0 * -du[i]) { /* u / -du < n0 / d0 (du < 0) */
            n0 = u[i];
            d0 = -du[i];
        }
    for (k = 0; k < SOCP_NC; ++k) {
        int q = qdim[k];
        double n = jn[k], w = n + u[o], ud = 0.0, m = 0.0, tt, den;
        for (i = 1; i < q; ++i) ud += u[o + i] * du[o + i];
        tt = du[o] * w - ud; /* t n w */
        for (i = 1; i < q; ++i) {
            double r1 = du[o + i] * n * w - tt * u[o + i]; /* (du1 - t u1) n w */
            m += r1 * r1;
        }
        den = sqrt(m) - w * (u[o] * du[o] - ud); /* (|rho1| - rho0) n^2 w */
        if (n * n * w * d0 < n0 * den) { /* a <= n^2 w / den */
            n0 = n * n * w;
            d0 = den;
        }
        o += q;
    }
    *an = n0;
    *ad = d0;
}

/* move a point strictly inside K: add (1 + t) e, t the largest "negative eigenvalue", where it is not inside with
   a margin */
static void socp_into_cone(const int* qdim, double* u) {
    int k, i, o = SOCP_NL;
    double worst = INFINITY;
    for (i = 0; i < SOCP_NL; ++i)
        if (u[i] < worst) worst = u[i];
    for (k = 0; k < SOCP_NC; ++k) {
        double nrm = 0.0;
        for (i = 1; i < qdim[k]; ++i) nrm += u[o + i] * u[o + i];
        if (u[o] - sqrt(nrm) < worst) worst = u[o] - sqrt(nrm);
        o += qdim[k];
    }
    if (worst < 1e-2) {
        double shift = 1.0 - worst;
        o = SOCP_NL;
        for (i = 0; i < SOCP_NL; ++i) u[i] += shift;
        for (k = 0; k < SOCP_NC; ++k) {
            u[o] += shift;
            o += qdim[k];
        }
    }
}

static int socp_scale(const int* qdim, const double* s, const double* z, socp_scaling* sc, double* lam) {
    int k, i, o = SOCP_NL;
    for (i = 0; i < SOCP_NL; ++i) {
        if (!(s[i] > 0.0 && z[i] > 0.0)) return 1;
        lam[i] = sqrt(s[i] * z[i]);
        sc->lw[i] = lam[i] / z[i]; /* sqrt(s / z) */
        sc->ilw[i] = lam[i] / s[i];
    }
    for (k = 0; k < SOCP_NC; ++k) {
        int q = qdim[k];
        double ss = socp_det(s + o, q), zz = socp_det(z + o, q), sn, zn, isn, izn, gam, dot = 0.0, u0, v0, f;
        double sb[SOCP_QMAX], zb[SOCP_QMAX];
        if (!(ss > 0.0 && zz > 0.0 && s[o] > 0.0 && z[o] > 0.0)) return 1;
        sn = sqrt(ss);
        zn = sqrt(zz);
        sc->sn[k] = sn;
        sc->zn[k] = zn;
        isn = 1.0 / sn;
        izn = 1.0 / zn;
        for (i = 0; i < q; ++i) {
            sb[i] = s[o + i] * isn;
            zb[i] = z[o + i] * izn;
            dot += sb[i] * zb[i];
        }
        gam = sqrt(0.5 * (1.0 + dot)); /* dot >= 1 for unit points of Q: no cancellation */
        /* u = (sb + J zb) / (2 gam) is the NT point (Q_u zb = sb, u'Ju = 1); W uses its Jordan square root
           v (v o v = u: v0 = sqrt((u0 + 1) / 2), v1 = u1 / (2 v0)), so that W^2 z = s */
        f = 0.5 / gam;
        u0 = (sb[0] + zb[0]) * f;
        v0 = sqrt(0.5 * (u0 + 1.0));
        f *= 0.5 / v0;
        sc->w[k][0] = v0;
        for (i = 1; i < q; ++i) sc->w[k][i] = (sb[i] - zb[i]) * f;
        sc->beta[k] = sqrt(sn * izn);
        sc->ibeta[k] = sqrt(zn * isn);
        o += q;
    }
    {
        double l[SOCP_NL + 1];
        for (i = 0; i < SOCP_NL; ++i) l[i] = lam[i];
        socp_apply_w(sc, qdim, z, lam, 0);
        for (i = 0; i < SOCP_NL; ++i) lam[i] = l[i]; /* sqrt(s z), exact where W z rounds */
    }
    return 0;
}

/* The Newton system of one iteration, G'dz = r1, G dx - W^2 dz = r2: the thin QR factor of A = W^-1 G, computed by
   Householder reflections: Q1 by columns (Q[k]), R upper with its diagonal's reciprocals in ri */
typedef struct {
    double Q[SOCP_NX][SOCP_NS];
    double R[SOCP_NX][SOCP_NX], ri[SOCP_NX];
} socp_kkt;

/* b = (I - t v v') b */
static void socp_reflect(const double* restrict v, double t, double* restrict b) {
    double d0 = 0.0, d1 = 0.0; /* two partial sums: half the dependency chain */
    int r;
    for (r = 0; r + 1 < SOCP_NS; r += 2) {
        d0 += v[r] * b[r];
        d1 += v[r + 1] * b[r + 1];
    }
    if (r < SOCP_NS) d0 += v[r] * b[r];
    d0 = (d0 + d1) * t;
    for (r = 0; r < SOCP_NS; ++r) b[r] -= d0 * v[r];
}

static int socp_factor(const double G[SOCP_NS][SOCP_NX], const int* qdim, const socp_scaling* sc, socp_kkt* kk) {
    double V[SOCP_NX][SOCP_NS], tq[SOCP_NX], col[SOCP_NS]; /* the reflectors I - tq v v', zero above row j */
    int i, j, r;
    for (j = 0; j < SOCP_NX; ++j) { /* W^-1 G, column by column */
        for (r = 0; r < SOCP_NS; ++r) col[r] = G[r][j];
        socp_apply_w(sc, qdim, col, V[j], 1);
    }
    for (j = 0; j < SOCP_NX; ++j) {
        double* v = V[j];
        double nrm = 0.0, alpha;
        for (r = j; r < SOCP_NS; ++r) nrm += v[r] * v[r];
        nrm = sqrt(nrm);
        if (!(nrm > 0.0) || !isfinite(nrm)) return 1;
        for (r = 0; r < j; ++r) {
            kk->R[r][j] = v[r];
            kk->R[j][r] = 0.0;
            v[r] = 0.0;
        }
        alpha = v[j] > 0.0 ? -nrm : nrm; /* v0 = a0 - alpha without cancellation */
        v[j] -= alpha;
        kk->R[j][j] = alpha;
        kk->ri[j] = 1.0 / alpha;
        tq[j] = -1.0 / (alpha * v[j]); /* 2 / v'v, v'v = 2 nrm (nrm + |a0|) = -2 alpha v0 */
        for (i = j + 1; i < SOCP_NX; ++i) socp_reflect(v, tq[j], V[i]);
    }
    for (j = 0; j < SOCP_NX; ++j) { /* Q1 e_j = H_0 ... H_j e_j (H_i e_j = e_j for i > j) */
        double* q = kk->Q[j];
        double f = tq[j] * V[j][j];
        for (r = 0; r < SOCP_NS; ++r) q[r] = -f * V[j][r];
        q[j] += 1.0;
        for (i = j - 1; i >= 0; --i) socp_reflect(V[i], tq[i], q);
    }
    return 0;
}

/* one solve with the factor: A = W^-1 G = Q1 R, b = W^-1 r2: R'y = r1, R dx = y + Q1'b, u = A dx - b =
   Q1 (y + Q1'b) - b, dz = W^-1 u (u = W dz returned too) */
static void socp_solve_once(const socp_kkt* restrict kk, const int* qdim, const socp_scaling* sc,
                            const double* restrict r1, const double* restrict r2, double* restrict dx,
                            double* restrict dz, double* restrict u) {
    double b[SOCP_NS], y[SOCP_NX], c1[SOCP_NX];
    int i, k, r;
    socp_apply_w(sc, qdim, r2, b, 1);
    for (k = 0; k < SOCP_NX; ++k) {
        const double* q = kk->Q[k];
        double v = 0.0;
        for (r = 0; r < SOCP_NS; ++r) v += q[r] * b[r];
        c1[k] = v;
    }
    for (i = 0; i < SOCP_NX; ++i) { /* R'y = r1 */
        double v = r1[i];
        for (k = 0; k < i; ++k) v -= kk->R[k][i] * y[k];
        y[i] = v * kk->ri[i];
    }
    for (i = 0; i < SOCP_NX; ++i) y[i] += c1[i];
    for (i = SOCP_NX - 1; i >= 0; --i) { /* R dx = y + Q1'b */
        double v = y[i];
        for (k = i + 1; k < SOCP_NX; ++k) v -= kk->R[i][k] * dx[k];
        dx[i] = v * kk->ri[i];
    }
    for (r = 0; r < SOCP_NS; ++r) {
        double v = -b[r];
        for (k = 0; k < SOCP_NX; ++k) v += kk->Q[k][r] * y[k];
        u[r] = v;
    }
    socp_apply_w(sc, qdim, u, dz, 1);
}

/* What one iteration's directions share: the data, the scaling and its factor, lam = W z, and the solution of
   the system for the tau column, G'dz1 = -c, G dx1 - W^2 dz1 = h, with w1 = |W dz1|^2 */
typedef struct {
    const double (*G)[SOCP_NX];
    const double *c, *h;
    const int* qdim;
    socp_scaling sc;
    socp_kkt kk;
    double lam[SOCP_NS], dx1[SOCP_NX], dz1[SOCP_NS], w1, tau, kappa;
} socp_work;

/* The bordered system of the embedding's Newton step (ds and dkappa eliminated):
       G'dz + c dtau = r1,   G dx - W^2 dz - h dtau = r2,   c'dx + h'dz - (kappa / tau) dtau = r3
   by one solve with the factor: (dx, dz) = (dx2, dz2) + dtau (dx1, dz1), dtau from the last row, where
   c'dx1 + h'dz1 = -|W dz1|^2 makes its pivot -(w1 + kappa / tau) < 0 */
static void socp_bordered(const socp_work* wk, const double* r1, const double* r2, double r3, double* dx, double* dz,
                          double* dtau) {
    double num = -r3, u[SOCP_NS];
    int i, r;
    socp_solve_once(&wk->kk, wk->qdim, &wk->sc, r1, r2, dx, dz, u);
    for (i = 0; i < SOCP_NX; ++i) num += wk->c[i] * dx[i];
    for (r = 0; r < SOCP_NS; ++r) num += wk->h[r] * dz[r];
    *dtau = num / (wk->w1 + wk->kappa / wk->tau);
    for (i = 0; i < SOCP_NX; ++i) dx[i] += *dtau * wk->dx1[i];
    for (r = 0; r < SOCP_NS; ++r) dz[r] += *dtau * wk->dz1[r];
}

/* One direction.  Right sides: d (the fraction of the residuals to remove), rx = G'z + c tau, rz = G x + s - h tau,
   rt = kappa + c'x + h'z; of the linearised complementarity lam o (W^-1 ds + W dz) = rc, wt = W (lam \ rc), and
   tau dkappa + kappa dtau = rk.  With refine, iterative refinement on the unscaled bordered system until its
   residual is at the rounding level (1e-14 of the right side) or stops falling by half (at most 3 corrections; one
   that made it worse is undone). */
static void socp_direction(const socp_work* wk, double d, const double* rx, const double* rz, double rt,
                           const double* wt, double rk, int refine, double* dx, double* ds, double* dz, double* dtau,
                           double* dkappa) {
    const double(*G)[SOCP_NX] = wk->G;
    double r1[SOCP_NX], r2[SOCP_NS], r3, t[SOCP_NS], u[SOCP_NS], e1[SOCP_NX], e2[SOCP_NS], cx[SOCP_NX], cz[SOCP_NS];
    double ct = 0.0, prev = INFINITY, floor = 0.0, kt = wk->kappa / wk->tau;
    int i, r, step;
    for (i = 0; i < SOCP_NX; ++i) r1[i] = -d * rx[i];
    for (r = 0; r < SOCP_NS; ++r) r2[r] = -d * rz[r] - wt[r];
    r3 = -d * rt - rk / wk->tau;
    socp_bordered(wk, r1, r2, r3, dx, dz, dtau);
    if (refine) {
        floor = fabs(r3);
        for (i = 0; i < SOCP_NX; ++i)
            if (fabs(r1[i]) > floor) floor = fabs(r1[i]);
        for (r = 0; r < SOCP_NS; ++r)
            if (fabs(r2[r]) > floor) floor = fabs(r2[r]);
        floor *= 1e-14;
    }
    for (step = 0; refine; ++step) {
        double nrm, e3 = r3 + kt * *dtau;
        socp_apply_w(&wk->sc, wk->qdim, dz, t, 0);
        socp_apply_w(&wk->sc, wk->qdim, t, u, 0);
        for (i = 0; i < SOCP_NX; ++i) {
            double v = r1[i] - wk->c[i] * *dtau;
            for (r = 0; r < SOCP_NS; ++r) v -= G[r][i] * dz[r];
            e1[i] = v;
            e3 -= wk->c[i] * dx[i];
        }
        for (r = 0; r < SOCP_NS; ++r) {
            double v = r2[r] + u[r] + wk->h[r] * *dtau;
            for (i = 0; i < SOCP_NX; ++i) v -= G[r][i] * dx[i];
            e2[r] = v;
            e3 -= wk->h[r] * dz[r];
        }
        nrm = fabs(e3);
        for (i = 0; i < SOCP_NX; ++i)
            if (fabs(e1[i]) > nrm) nrm = fabs(e1[i]);
        for (r = 0; r < SOCP_NS; ++r)
            if (fabs(e2[r]) > nrm) nrm = fabs(e2[r]);
        if (step > 0 && !(nrm < prev)) {
            for (i = 0; i < SOCP_NX; ++i) dx[i] -= cx[i];
            for (r = 0; r < SOCP_NS; ++r) dz[r] -= cz[r];
            *dtau -= ct;
            break;
        }
        if (step == 3 || nrm <= floor || !(nrm < 0.5 * prev)) break;
        prev = nrm;
        socp_bordered(wk, e1, e2, e3, cx, cz, &ct);
        for (i = 0; i < SOCP_NX; ++i) dx[i] += cx[i];
        for (r = 0; r < SOCP_NS; ++r) dz[r] += cz[r];
        *dtau += ct;
    }
    *dkappa = (rk - wk->kappa * *dtau) / wk->tau;
    /* ds from the primal row G dx + ds - h dtau = -d rz (not from the complementarity row, ds = W (t - W dz), equal
       to it to the refined residual): the primal residual then falls by exactly the step taken */
    for (r = 0; r < SOCP_NS; ++r) {
        double v = -d * rz[r] + wk->h[r] * *dtau;
        for (i = 0; i < SOCP_NX; ++i) v -= G[r][i] * dx[i];
        ds[r] = v;
    }
}

/* the largest step in (0, amax] keeping s, z, tau, kappa inside their cones */
static double socp_step(const socp_scaling* sc, const int* qdim, const double* s, const double* ds, const double* z,
                        const double* dz, double tau, double dtau, double kappa, double dkappa, double amax) {
    double an = amax, ad = 1.0;
    socp_max_step(qdim, s, ds, sc->sn, &an, &ad);
    socp_max_step(qdim, z, dz, sc->zn, &an, &ad);
    if (tau * ad < an * -dtau) {
        an = tau;
        ad = -dtau;
    }
    if (kappa * ad < an * -dkappa) {
        an = kappa;
        ad = -dkappa;
    }
    return an / ad;
}

/* Solve the program; tol: relative feasibility and gap tolerance (clarabel's tol_feas / tol_gap_*). */
static void socp_solve(const double* c, const double G[SOCP_NS][SOCP_NX], const double* h, const int* qdim,
                       double tol, int max_iter, socp_result* res) {
    double *x = res->x, *s = res->s, *z = res->z, tau = 1.0, kappa = 1.0;
    double rx[SOCP_NX], rz[SOCP_NS], rc[SOCP_NS], ll[SOCP_NS], r1[SOCP_NX], tmp2[SOCP_NS], tmp3[SOCP_NS];
    double dxa[SOCP_NX], dsa[SOCP_NS], dza[SOCP_NS], dx[SOCP_NX], ds[SOCP_NS], dz[SOCP_NS];
    double hn = 0.0, cn = 0.0, best_err = INFINITY, bx[SOCP_NX], bs[SOCP_NS], bzv[SOCP_NS];
    double binfo[4] = {0.0, 0.0, 0.0, 0.0};
    int i, r, it, deg = SOCP_NL + SOCP_NC, best_it = 0;
    socp_work wk;
    wk.G = G;
    wk.c = c;
    wk.h = h;
    wk.qdim = qdim;
    for (r = 0; r < SOCP_NS; ++r) hn += h[r] * h[r];
    for (i = 0; i < SOCP_NX; ++i) cn += c[i] * c[i];
    hn = sqrt(hn);
    cn = sqrt(cn);
    /* start (CVXOPT's): x = argmin |G x - h|, s = h - G x, z = G (G'G)^-1 (-c) (G'z = -c), both moved into the
       cone; tau = kappa = 1.  The system with W = I. */
    for (i = 0; i < SOCP_NL; ++i) wk.sc.lw[i] = wk.sc.ilw[i] = 1.0;
    for (i = 0; i < SOCP_NC; ++i) {
        wk.sc.beta[i] = wk.sc.ibeta[i] = 1.0;
        wk.sc.w[i][0] = 1.0;
        for (r = 1; r < SOCP_QMAX; ++r) wk.sc.w[i][r] = 0.0;
    }
    res->status = 2;
    res->iterations = 0;
    if (socp_factor(G, qdim, &wk.sc, &wk.kk)) return;
    for (i = 0; i < SOCP_NX; ++i) r1[i] = 0.0;
    socp_solve_once(&wk.kk, qdim, &wk.sc, r1, h, x, dz, tmp3); /* G'dz = 0, G x - dz = h: dz = G x - h = -s */
    for (r = 0; r < SOCP_NS; ++r) {
        s[r] = -dz[r];
        tmp2[r] = 0.0;
    }
    for (i = 0; i < SOCP_NX; ++i) r1[i] = -c[i];
    socp_solve_once(&wk.kk, qdim, &wk.sc, r1, tmp2, dx, z, tmp3);
    socp_into_cone(qdim, s);
    socp_into_cone(qdim, z);
    res->status = 1;
    for (it = 0; it <= max_iter; ++it) {
        double pcost, dcost, gap = 0.0, pres = 0.0, dres = 0.0, cx = 0.0, hz = 0.0, gres = 0.0, pinf = 0.0, mu, sigma;
        double a, rt, dtaua, dkapa, dtau, dkap, err, rel;
        for (i = 0; i < SOCP_NX; ++i) rx[i] = 0.0;
        for (r = 0; r < SOCP_NS; ++r) { /* one pass over G: G x and G'z */
            double v = s[r];
            for (i = 0; i < SOCP_NX; ++i) {
                v += G[r][i] * x[i];
                rx[i] += G[r][i] * z[r];
            }
            pinf += v * v;
            v -= h[r] * tau;
            rz[r] = v;
            pres += v * v;
            hz += h[r] * z[r];
            gap += s[r] * z[r];
        }
        for (i = 0; i < SOCP_NX; ++i) {
            gres += rx[i] * rx[i];
            rx[i] += c[i] * tau;
            dres += rx[i] * rx[i];
            cx += c[i] * x[i];
        }
        rt = kappa + cx + hz;
        pcost = cx / tau;
        dcost = -hz / tau;
        pres = sqrt(pres) / tau / (1.0 > hn ? 1.0 : hn);
        dres = sqrt(dres) / tau / (1.0 > cn ? 1.0 : cn);
        gap /= tau * tau;
        /* the relative gap when the costs have one sign, over the smaller */
        rel = (pcost > 0.0) == (dcost > 0.0) && (pcost != 0.0 || dcost != 0.0)
                  ? gap / (fabs(pcost) < fabs(dcost) ? fabs(pcost) : fabs(dcost))
                  : INFINITY;
        res->pcost = pcost;
        res->dcost = dcost;
        res->pres = pres;
        res->dres = dres;
        res->iterations = it;
        if (pres <= tol && dres <= tol && (gap <= tol || rel <= tol)) {
            for (i = 0; i < SOCP_NX; ++i) x[i] /= tau;
            for (r = 0; r < SOCP_NS; ++r) {
                s[r] /= tau;
                z[r] /= tau;
            }
            res->status = 0;
            return;
        }
        /* certificates of infeasibility (the unnormalised iterates): G'z = 0 with h'z < 0, G x + s = 0 with c'x < 0 */
        if (hz < 0.0 && sqrt(gres) <= tol * -hz) {
            for (r = 0; r < SOCP_NS; ++r) z[r] /= -hz;
            res->status = 4;
            return;
        }
        if (cx < 0.0 && sqrt(pinf) <= tol * -cx) {
            for (i = 0; i < SOCP_NX; ++i) x[i] /= -cx;
            res->status = 5;
            return;
        }
        err = pres > dres ? pres : dres;
        if ((gap < rel ? gap : rel) > err) err = gap < rel ? gap : rel;
        if (err < best_err) { /* keep the best iterate: near the optimum rounding can make the next worse */
            best_err = err;
            best_it = it;
            for (i = 0; i < SOCP_NX; ++i) bx[i] = x[i] / tau;
            for (r = 0; r < SOCP_NS; ++r) {
                bs[r] = s[r] / tau;
                bzv[r] = z[r] / tau;
            }
            binfo[0] = pcost;
            binfo[1] = dcost;
            binfo[2] = pres;
            binfo[3] = dres;
        } else if (err > 100.0 * best_err && best_err <= 1e3 * tol) {
            break; /* diverging from an almost solved iterate: rounding dominates */
        }
        if (it == max_iter) break;
        if (socp_scale(qdim, s, z, &wk.sc, wk.lam)) break;
        if (socp_factor(G, qdim, &wk.sc, &wk.kk)) break;
        wk.tau = tau;
        wk.kappa = kappa;
        mu = (gap * tau * tau + tau * kappa) / (deg + 1);
        /* the tau column: G'dz1 = -c, G dx1 - W^2 dz1 = h (its error is refined away with the corrector's) */
        for (i = 0; i < SOCP_NX; ++i) r1[i] = -c[i];
        socp_solve_once(&wk.kk, qdim, &wk.sc, r1, h, wk.dx1, wk.dz1, tmp2);
        wk.w1 = 0.0;
        for (r = 0; r < SOCP_NS; ++r) wk.w1 += tmp2[r] * tmp2[r];
        /* predictor: rc = -lam o lam, rk = -tau kappa */
        /* predictor: rc = -lam o lam (W (lam \ rc) = -W lam = -s), rk = -tau kappa */
        for (r = 0; r < SOCP_NS; ++r) tmp3[r] = -s[r];
        socp_direction(&wk, 1.0, rx, rz, rt, tmp3, -tau * kappa, 0, dxa, dsa, dza, &dtaua, &dkapa);
        a = socp_step(&wk.sc, qdim, s, dsa, z, dza, tau, dtaua, kappa, dkapa, 1.0);
        sigma = 1.0 - a;
        sigma = sigma * sigma * sigma;
        /* corrector: rc = -lam o lam - (W^-1 dsa) o (W dza) + sigma mu e, rk = -tau kappa - dtaua dkapa + sigma mu */
        socp_jprod(qdim, wk.lam, wk.lam, ll);
        socp_apply_w(&wk.sc, qdim, dsa, tmp2, 1);
        socp_apply_w(&wk.sc, qdim, dza, tmp3, 0);
        socp_jprod(qdim, tmp2, tmp3, rc);
        for (r = 0; r < SOCP_NS; ++r) rc[r] = -ll[r] - rc[r];
        for (r = 0; r < SOCP_NL; ++r) rc[r] += sigma * mu;
        {
            int o = SOCP_NL, k;
            for (k = 0; k < SOCP_NC; ++k) {
                rc[o] += sigma * mu;
                o += qdim[k];
            }
        }
        /* refined near the solution only, where W, and so W^-1 G, grows ill-conditioned (before, the QR solve's
           relative error, eps cond(W^-1 G), is far below what the step needs) */
        socp_jdiv(qdim, wk.lam, rc, tmp2);
        socp_apply_w(&wk.sc, qdim, tmp2, tmp3, 0);
        socp_direction(&wk, 1.0 - sigma, rx, rz, rt, tmp3, -tau * kappa - dtaua * dkapa + sigma * mu,
                       err <= 1e4 * tol, dx, ds, dz, &dtau, &dkap);
        a = 0.99 * socp_step(&wk.sc, qdim, s, ds, z, dz, tau, dtau, kappa, dkap, 1.0 / 0.99);
        if (a > 1.0) a = 1.0;
        if (!(a > 1e-10)) break; /* no progress */
        for (i = 0; i < SOCP_NX; ++i) x[i] += a * dx[i];
        for (r = 0; r < SOCP_NS; ++r) {
            s[r] += a * ds[r];
            z[r] += a * dz[r];
        }
        tau += a * dtau;
        kappa += a * dkap;
    }
    /* not converged to tol: the best iterate, "almost solved" when it meets a reduced tolerance (as clarabel's
       AlmostSolved), else an iteration limit (1) or a numerical failure (2) */
    if (best_err < INFINITY) {
        memcpy(x, bx, sizeof(bx));
        memcpy(s, bs, sizeof(bs));
        memcpy(z, bzv, sizeof(bzv));
        res->pcost = binfo[0];
        res->dcost = binfo[1];
        res->pres = binfo[2];
        res->dres = binfo[3];
        res->iterations = best_it;
        if (best_err <= 1e3 * tol) {
            res->status = 3;
            return;
        }
    }
    res->status = it >= max_iter ? 1 : 2;
}
