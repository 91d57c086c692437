/* Hand-written integrators of the reference bridge (variant N-L): the baselines of
 * bench_integrator.py. Written the way one would without a generator or a shared runtime:
 *
 *   hw_dopri5  Dormand-Prince 5(4), the same step control as bg_integrator.c (safety 0.9, step
 *              ratio in [0.2, 5], RMS error norm over the dynamic states, steps stop at the record
 *              samples), guards checked at the step end and at nscan interior points of the
 *              dense output (the event semantics of bg_integrator.c: a crossing and re-crossing
 *              inside a step is caught; nscan 0 checks the step end only), a crossing located
 *              by Illinois on the dense output, one redo step to the event time (no Newton on
 *              the step map), the jump, a restart.
 *   hw_rk4     classical RK4 at a fixed step with the same event handling (cubic Hermite
 *              interpolant for the location).
 *
 * Both track the peaks of the seven unit and joint outputs (linear in the coordinates) with a
 * cubic Hermite on (y, dy/dt) across each step. The right-hand side is hw_rhs
 * (handwritten_won2008.c, no energy states); guards, jumps and initial modes are the generated
 * ones (the same switching logic; a hand-written one would compute the same few lines).
 * Units: kN, m, s, t. */
#include <math.h>
#include <string.h>
#ifdef HW_LOG
#include <stdio.h>
#endif

#include "won2008_N_L.h"

#define NX WON2008_N_L_NX
#define NG WON2008_N_L_NG
#define ND WON2008_N_L_ND
#define NQ 11
#define NPK 7
#define NSTEP (WON2008_N_L_X_backfill_A2_xm + 1)  /* states 0..NSTEP-1 hold every dynamic state (the energies among them stay 0) */
#define MAX_CASCADE 64

void hw_setup(const double *p);
int hw_rhs(double t, const double *x, const double *d, const double *p, const double *u, double *xdot);

typedef struct {
    double absmax[NPK];
    long events, steps, rejected, rhs_calls;
    double t_final;
    int status;
} hw_result;

int hw_dopri5(const double *acc, long n, double dt_rec, double rtol, double atol, const double *p, int nscan,
              hw_result *r);
int hw_rk4(const double *acc, long n, double dt_rec, double h, const double *p, hw_result *r);

static const int dyn[] = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20, 21,
                          WON2008_N_L_X_backfill_A1_xm, WON2008_N_L_X_pier_P1_z, WON2008_N_L_X_pier_P2_z,
                          WON2008_N_L_X_backfill_A2_xm};
#define NDYN ((int)(sizeof dyn / sizeof dyn[0]))

typedef struct {
    const double *acc;
    long n;
    double dt;
    const double *p;
    double d[ND + 1];
    long calls;
} ctx;

static double ag_at(const ctx *c, double t)
{
    double s = t / c->dt;
    long i = (long)s;
    if (i >= c->n - 1) return i == c->n - 1 && s == (double)i ? c->acc[i] : 0.0;
    return c->acc[i] + (c->acc[i + 1] - c->acc[i]) * (s - (double)i);
}

static void f(ctx *c, double t, const double *x, double *xd)
{
    double u = ag_at(c, t);
    c->calls++;
    hw_rhs(t, x, c->d, c->p, &u, xd);
}

static void g(ctx *c, double t, const double *x, double *gv)
{
    double u = ag_at(c, t);
    won2008_N_L_guards(t, x, c->d, c->p, &u, gv);
}

/* the seven outputs and their rates (velocities) */
static void outs(const double *x, double *y, double *yd)
{
    const double *v = x + NQ;
    y[0] = x[WON2008_N_L_X_u_S1]; yd[0] = v[WON2008_N_L_X_u_S1];
    y[1] = x[WON2008_N_L_X_u_S2]; yd[1] = v[WON2008_N_L_X_u_S2];
    y[2] = x[WON2008_N_L_X_u_S3]; yd[2] = v[WON2008_N_L_X_u_S3];
    y[3] = x[WON2008_N_L_X_u_A2]; yd[3] = v[WON2008_N_L_X_u_A2];
    y[4] = y[0] - y[1]; yd[4] = yd[0] - yd[1];
    y[5] = y[1] - y[2]; yd[5] = yd[1] - yd[2];
    y[6] = y[2] - y[3]; yd[6] = yd[2] - yd[3];
}

/* running |y| maxima over [0, h], from the cubic Hermite on (y0, y0', y1, y1') */
static void hermite_peaks(double *am, const double *y0, const double *d0, const double *y1, const double *d1, double h)
{
    int i, j;
    for (i = 0; i < NPK; ++i) {
        double m0 = h * d0[i], m1 = h * d1[i], a = 6 * y0[i] + 3 * m0 - 6 * y1[i] + 3 * m1;
        double b = -6 * y0[i] - 4 * m0 + 6 * y1[i] - 2 * m1, cc = m0, th[2], disc;
        int nr = 0;
        if (fabs(y1[i]) > am[i]) am[i] = fabs(y1[i]);
        if (cc * (a + b + cc) > 0.0) {                         /* same sign at the ends: an extremum */
            double v;                                           /* inside only past the vertex */
            if (a == 0.0) continue;
            v = -b / (2 * a);
            if (!(v > 0.0 && v < 1.0) || !(cc * (cc - b * b / (4 * a)) < 0.0)) continue;
        }
        if (a == 0.0) { if (b != 0.0) th[nr++] = -cc / b; }
        else {
            disc = b * b - 4 * a * cc;
            if (disc < 0.0) continue;
            disc = sqrt(disc);
            th[nr++] = (-b - disc) / (2 * a);
            th[nr++] = (-b + disc) / (2 * a);
        }
        for (j = 0; j < nr; ++j) {
            double s = th[j], s2, s3, v;
            if (!(s > 0.0 && s < 1.0)) continue;
            s2 = s * s; s3 = s2 * s;
            v = (2 * s3 - 3 * s2 + 1) * y0[i] + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * y1[i] + (s3 - s2) * m1;
            if (fabs(v) > am[i]) am[i] = fabs(v);
        }
    }
}

/* Dormand-Prince 5(4) */
static const double c2 = 0.2, c3 = 0.3, c4 = 0.8, c5 = 8.0 / 9.0, a21 = 0.2, a31 = 3.0 / 40.0, a32 = 9.0 / 40.0,
    a41 = 44.0 / 45.0, a42 = -56.0 / 15.0, a43 = 32.0 / 9.0, a51 = 19372.0 / 6561.0, a52 = -25360.0 / 2187.0,
    a53 = 64448.0 / 6561.0, a54 = -212.0 / 729.0, a61 = 9017.0 / 3168.0, a62 = -355.0 / 33.0,
    a63 = 46732.0 / 5247.0, a64 = 49.0 / 176.0, a65 = -5103.0 / 18656.0, a71 = 35.0 / 384.0,
    a73 = 500.0 / 1113.0, a74 = 125.0 / 192.0, a75 = -2187.0 / 6784.0, a76 = 11.0 / 84.0,
    e1 = 71.0 / 57600.0, e3 = -71.0 / 16695.0, e4 = 71.0 / 1920.0, e5 = -17253.0 / 339200.0,
    e6 = 22.0 / 525.0, e7 = -1.0 / 40.0, dd1 = -12715105075.0 / 11282082432.0,
    dd3 = 87487479700.0 / 32700410799.0, dd4 = -10690763975.0 / 1880347072.0,
    dd5 = 701980252875.0 / 199316789632.0, dd6 = -1453857185.0 / 822651844.0, dd7 = 69997945.0 / 29380423.0;

typedef struct { double k2[NX], k3[NX], k4[NX], k5[NX], k6[NX], tmp[NX]; } stages;

static void dp_step(ctx *c, double t, const double *x, const double *k1, double h, stages *s, double *xo, double *k7)
{
    int i;
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + h * a21 * k1[i];
    f(c, t + c2 * h, s->tmp, s->k2);
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + h * (a31 * k1[i] + a32 * s->k2[i]);
    f(c, t + c3 * h, s->tmp, s->k3);
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + h * (a41 * k1[i] + a42 * s->k2[i] + a43 * s->k3[i]);
    f(c, t + c4 * h, s->tmp, s->k4);
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + h * (a51 * k1[i] + a52 * s->k2[i] + a53 * s->k3[i] + a54 * s->k4[i]);
    f(c, t + c5 * h, s->tmp, s->k5);
    for (i = 0; i < NSTEP; ++i)
        s->tmp[i] = x[i] + h * (a61 * k1[i] + a62 * s->k2[i] + a63 * s->k3[i] + a64 * s->k4[i] + a65 * s->k5[i]);
    f(c, t + h, s->tmp, s->k6);
    for (i = 0; i < NSTEP; ++i)
        xo[i] = x[i] + h * (a71 * k1[i] + a73 * s->k3[i] + a74 * s->k4[i] + a75 * s->k5[i] + a76 * s->k6[i]);
    f(c, t + h, xo, k7);
}

static void rk4_step(ctx *c, double t, const double *x, const double *k1, double h, stages *s, double *xo, double *k5)
{
    int i;
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + 0.5 * h * k1[i];
    f(c, t + 0.5 * h, s->tmp, s->k2);
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + 0.5 * h * s->k2[i];
    f(c, t + 0.5 * h, s->tmp, s->k3);
    for (i = 0; i < NSTEP; ++i) s->tmp[i] = x[i] + h * s->k3[i];
    f(c, t + h, s->tmp, s->k4);
    for (i = 0; i < NSTEP; ++i) xo[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * (s->k2[i] + s->k3[i]) + s->k4[i]);
    f(c, t + h, xo, k5);
}

/* the state at t + th h on the current step: DOPRI5 dense output or cubic Hermite (RK4) */
typedef struct { int dopri; double h; const double *x0, *x1, *f0, *f1; double r[5][NX]; } dense;

static void dense_prepare(dense *D, const stages *s)
{
    int i;
    if (!D->dopri) return;
    for (i = 0; i < NSTEP; ++i) {
        double r2 = D->x1[i] - D->x0[i], r3 = D->h * D->f0[i] - r2;
        D->r[0][i] = D->x0[i]; D->r[1][i] = r2; D->r[2][i] = r3; D->r[3][i] = r2 - D->h * D->f1[i] - r3;
        D->r[4][i] = D->h * (dd1 * D->f0[i] + dd3 * s->k3[i] + dd4 * s->k4[i] + dd5 * s->k5[i] + dd6 * s->k6[i] +
                             dd7 * D->f1[i]);
    }
}

static void dense_at(const dense *D, double th, double *out)
{
    int i;
    memcpy(out, D->x0, sizeof(double) * NX);
    if (D->dopri) {
        double s = 1.0 - th;
        for (i = 0; i < NSTEP; ++i)
            out[i] = D->r[0][i] + th * (D->r[1][i] + s * (D->r[2][i] + th * (D->r[3][i] + s * D->r[4][i])));
    } else {
        double t2 = th * th, t3 = t2 * th, h00 = 2 * t3 - 3 * t2 + 1, h10 = t3 - 2 * t2 + th, h01 = -2 * t3 + 3 * t2,
               h11 = t3 - t2;
        for (i = 0; i < NSTEP; ++i)
            out[i] = h00 * D->x0[i] + h10 * D->h * D->f0[i] + h01 * D->x1[i] + h11 * D->h * D->f1[i];
    }
}

/* Illinois on the guard k over the interpolant; phi(a) > 0 >= phi(b). Returns theta. */
static double locate(ctx *c, const dense *D, double t, int k, double a, double fa, double b, double fb)
{
    double xs[NX], gv[NG], tol = 1e-13 / D->h;
    int it, side = 0;
    for (it = 0; it < 60 && b - a > tol; ++it) {
        double m = (a * fb - b * fa) / (fb - fa), fm;
        if (!(m > a && m < b)) m = 0.5 * (a + b);
        dense_at(D, m, xs);
        g(c, t + m * D->h, xs, gv);
        fm = gv[k];
        if (fm <= 0.0) { b = m; fb = fm; if (side == -1) fa *= 0.5; side = -1; }
        else { a = m; fa = fm; if (side == 1) fb *= 0.5; side = 1; }
    }
    return b;
}

static int run(int dopri, const double *acc, long n, double dt_rec, double h0, double rtol, double atol,
               const double *p, int nscan, hw_result *r)
{
    static double x[NX], x1[NX], f0[NX], f1[NX], xe[NX], fe[NX];
    static stages S;
    static dense D;
    double g0[NG], g1[NG], y0[NPK], d0[NPK], y1[NPK], d1[NPK], t = 0.0, t1 = (double)(n - 1) * dt_rec, h = h0;
    double hn = h0;    /* DOPRI5: the natural step (before clipping at the record samples) */
    unsigned char armed[NG], arm[NG];
    ctx c;
    int k, i;
    long grid = 0;
    memset(r, 0, sizeof *r);
    memset(x1, 0, sizeof x1); memset(f0, 0, sizeof f0); memset(f1, 0, sizeof f1); memset(fe, 0, sizeof fe);
    memset(&S, 0, sizeof S);
    c.acc = acc; c.n = n; c.dt = dt_rec; c.p = p; c.calls = 0;
    hw_setup(p);
    won2008_N_L_init_state(p, x);
    { double u = acc[0]; won2008_N_L_init_modes(0.0, x, c.d, p, &u); }
    f(&c, t, x, f0);
    g(&c, t, x, g0);
    for (k = 0; k < NG; ++k) armed[k] = g0[k] > 0.0;
    outs(x, y0, d0);
    for (i = 0; i < NPK; ++i) r->absmax[i] = fabs(y0[i]);
    D.dopri = dopri;
    while (t < t1 - 1e-12 * (t1 + 1.0)) {
        double err = 0.0, th = 2.0;
        int kk = -1, clipped = 0;
        if (dopri) {
            double stop = dt_rec * (floor(t / dt_rec + 1e-9) + 1.0);
            if (stop > t1) stop = t1;
            h = hn;
            if (t + h > stop) { h = stop - t; clipped = 1; }
            dp_step(&c, t, x, f0, h, &S, x1, f1);
            for (i = 0; i < NDYN; ++i) {
                int j = dyn[i];
                double e = h * (e1 * f0[j] + e3 * S.k3[j] + e4 * S.k4[j] + e5 * S.k5[j] + e6 * S.k6[j] + e7 * f1[j]);
                double sc = atol + rtol * fmax(fabs(x[j]), fabs(x1[j]));
                err += (e / sc) * (e / sc);
            }
            err = sqrt(err / NDYN);
            if (!(err <= 1.0)) {
                r->rejected++;
                hn = h * fmax(0.2, 0.9 * pow(err, -0.2));
                if (!(hn > 1e-12)) { r->status = -3; break; }
                continue;
            }
        } else {
            double tg = (double)(grid + 1) * h0;
            if (tg > t1) tg = t1;
            h = tg - t;
            if (h <= 1e-9 * h0) { grid++; continue; }
            rk4_step(&c, t, x, f0, h, &S, x1, f1);
        }
        if (!isfinite(x1[0])) { r->status = -2; break; }
        g(&c, t + h, x1, g1);
        /* guards at nscan interior points of the interpolant and at the step end: the earliest
           crossing of an armed guard; a disarmed one that went negative at the first point fires
           at the restart; a guard that is positive at a point is armed from there on */
        {
            double gp[NG], gj[NG], xs[NX], thp = 0.0;
            int j, prepared = 0;
            memcpy(gp, g0, sizeof gp);
            memcpy(arm, armed, sizeof arm);
            for (j = 1; j <= nscan + 1 && kk < 0; ++j) {
                double thj = (double)j / (double)(nscan + 1);
                if (j <= nscan) {
                    if (!prepared) { D.h = h; D.x0 = x; D.x1 = x1; D.f0 = f0; D.f1 = f1; dense_prepare(&D, &S); prepared = 1; }
                    dense_at(&D, thj, xs);
                    g(&c, t + thj * h, xs, gj);
                } else memcpy(gj, g1, sizeof gj);
                if (j == 1)
                    for (k = 0; k < NG; ++k)
                        if (!arm[k] && g0[k] <= 0.0 && gj[k] < 0.0) { th = 0.0; kk = k; break; }
                if (kk >= 0) break;
                for (k = 0; k < NG; ++k) {
                    double tk;
                    if (!(arm[k] && gj[k] <= 0.0)) continue;
                    if (!prepared) { D.h = h; D.x0 = x; D.x1 = x1; D.f0 = f0; D.f1 = f1; dense_prepare(&D, &S); prepared = 1; }
                    tk = (gj[k] == 0.0 && j == nscan + 1) ? 1.0
                         : locate(&c, &D, t, k, thp, gp[k] > 0.0 ? gp[k] : 1e-300, thj, gj[k]);
                    if (tk < th) { th = tk; kk = k; }
                }
                if (kk >= 0) break;
                for (k = 0; k < NG; ++k) if (gj[k] > 0.0) arm[k] = 1;
                memcpy(gp, gj, sizeof gp);
                thp = thj;
            }
        }
        if (kk >= 0) {
            memcpy(armed, arm, sizeof arm);
            if (th > 0.0) {
                double tau = th * h;
                if (dopri) dp_step(&c, t, x, f0, tau, &S, xe, fe);
                else rk4_step(&c, t, x, f0, tau, &S, xe, fe);
                outs(xe, y1, d1);
                hermite_peaks(r->absmax, y0, d0, y1, d1, tau);
                t += tau;
                memcpy(x, xe, sizeof x);
                r->steps++;
            }
            /* the jump and every guard that is due at the same instant (guard-index order) */
            {
                int cascade = 0, due = kk;
                unsigned char isdue[NG];
                g(&c, t, x, g0);
                for (k = 0; k < NG; ++k) isdue[k] = armed[k] && g0[k] <= 0.0;
                isdue[kk] = 1;
                for (;;) {
                    int mi;
                    for (due = 0; due < NG && !isdue[due]; ++due) {}
                    if (due == NG) break;
                    if (++cascade > MAX_CASCADE) { r->status = -4; r->t_final = t; return -4; }
                    { double u = ag_at(&c, t); won2008_N_L_jump(due, t, x, c.d, p, &u); }
                    r->events++;
#ifdef HW_LOG
                    fprintf(stderr, "%.12f %d\n", t, due);
#endif
                    g(&c, t, x, g0);
                    mi = won2008_N_L_guard_mode(due);
                    for (k = 0; k < NG; ++k) {
                        if (won2008_N_L_guard_mode(k) == mi) { armed[k] = g0[k] > 0.0; isdue[k] = 0; }
                        else isdue[k] = armed[k] && g0[k] <= 0.0;
                    }
                }
            }
            f(&c, t, x, f0);
            outs(x, y0, d0);
            if (!dopri && (double)(grid + 1) * h0 - t <= 1e-9 * h0) grid++;
            continue;
        }
        outs(x1, y1, d1);
        hermite_peaks(r->absmax, y0, d0, y1, d1, h);
        memcpy(y0, y1, sizeof y0); memcpy(d0, d1, sizeof d0);
        t += h;
        memcpy(x, x1, sizeof x); memcpy(f0, f1, sizeof f0); memcpy(g0, g1, sizeof g0);
        memcpy(armed, arm, sizeof arm);
        r->steps++;
        if (dopri) {
            double fac = fmin(5.0, fmax(0.2, err > 0.0 ? 0.9 * pow(err, -0.2) : 5.0));
            if (!clipped) hn = fac * h;
            else if (fac * h > hn) hn = fac * h;
        }
        else grid++;
    }
    r->t_final = t;
    r->rhs_calls = c.calls;
    return r->status;
}

int hw_dopri5(const double *acc, long n, double dt_rec, double rtol, double atol, const double *p, int nscan,
              hw_result *r)
{
    return run(1, acc, n, dt_rec, 1e-4, rtol, atol, p, nscan, r);
}

int hw_rk4(const double *acc, long n, double dt_rec, double h, const double *p, hw_result *r)
{
    return run(0, acc, n, dt_rec, h, 0.0, 0.0, p, 0, r);
}
