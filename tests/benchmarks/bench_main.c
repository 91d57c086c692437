#define _POSIX_C_SOURCE 199309L
/* Timing harness of bench_rhs.py: generated vs hand-written right-hand side of the reference
 * bridge, alone and inside the shared integrator. Prints key=value lines. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bg_integrator.h"
#include "won2008_N_L.h"

void hw_setup(const double *p);
int hw_rhs(double t, const double *x, const double *d, const double *p, const double *u, double *xdot);
const bg_model *won2008_N_L_bg_model(void);

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, int n)
{
    qsort(v, (size_t)n, sizeof(double), cmp);
    return v[n / 2];
}

typedef int (*rhs_t)(double, const double *, const double *, const double *, const double *, double *);

static double time_rhs(rhs_t f, const double *x0, const double *d, const double *p, long n)
{
    double x[WON2008_N_L_NX], xd[WON2008_N_L_NX], u[1] = {1.0}, s = 0.0, t0, t1;
    long i;
    memcpy(x, x0, sizeof x);
    t0 = now();
    for (i = 0; i < n; ++i) {
        x[0] += 1e-15;
        u[0] = 0.5 + 1e-9 * (double)(i & 7);
        f(0.0, x, d, p, u, xd);
        s += xd[i % WON2008_N_L_NX];
    }
    t1 = now();
    if (s == 12345.678) printf("#\n");
    return (t1 - t0) / (double)n * 1e9;
}

int main(int argc, char **argv)
{
    static double acc[100000];
    double p[WON2008_N_L_NP], x[WON2008_N_L_NX], d[WON2008_N_L_ND + 1], xd1[WON2008_N_L_NX], xd2[WON2008_N_L_NX], u[1];
    double tg[9], th[9], maxdiff = 0.0;
    long n = 0, k;
    int i, j, rep;
    FILE *f;
    const bg_model *gm = won2008_N_L_bg_model();
    bg_model hm = *gm;
    if (argc < 3) return 2;
    f = fopen(argv[1], "r");
    if (!f) return 2;
    while (n < 100000 && fscanf(f, "%*f %lf", &acc[n]) == 1) ++n;
    fclose(f);
    f = fopen(argv[2], "r");      /* default user parameters, one per line */
    if (!f) return 2;
    for (i = 0; i < WON2008_N_L_NP_USER; ++i)
        if (fscanf(f, "%lf", &p[i]) != 1) return 2;
    fclose(f);
    won2008_N_L_derived_params(p);
    hw_setup(p);
    hm.rhs = hw_rhs;
    /* 1. the baseline is the same model: compare at pseudo-random states in every mode */
    srand(3);
    for (k = 0; k < 20000; ++k) {
        for (i = 0; i < WON2008_N_L_NX; ++i) x[i] = 0.1 * ((double)rand() / RAND_MAX - 0.5);
        x[WON2008_N_L_X_backfill_A1_xm] = 0.001 + 0.05 * (double)rand() / RAND_MAX;
        x[WON2008_N_L_X_backfill_A2_xm] = 0.001 + 0.05 * (double)rand() / RAND_MAX;
        for (j = 0; j < WON2008_N_L_ND; ++j) d[j] = (double)(rand() % 2);
        d[WON2008_N_L_D_backfill_A1] = (double)(rand() % 4);
        d[WON2008_N_L_D_backfill_A2] = (double)(rand() % 4);
        d[WON2008_N_L_D_bearing_S1_P1] = (double)(rand() % 3);
        d[WON2008_N_L_D_pier_P1] = (double)(rand() % 3);
        u[0] = (double)rand() / RAND_MAX - 0.5;
        won2008_N_L_rhs(0.0, x, d, p, u, xd1);
        hw_rhs(0.0, x, d, p, u, xd2);
        for (i = 0; i < WON2008_N_L_NX; ++i) {
            double sc = fabs(xd1[i]) + 1e-6;
            double e = fabs(xd1[i] - xd2[i]) / sc;
            if (e > maxdiff) maxdiff = e;
        }
    }
    printf("baseline_max_rel_diff=%.3g\n", maxdiff);
    /* 2. rhs cost */
    for (i = 0; i < WON2008_N_L_NX; ++i) x[i] = 0.01 * (i + 1);
    x[WON2008_N_L_X_backfill_A1_xm] = 0.004;
    x[WON2008_N_L_X_backfill_A2_xm] = 0.004;
    for (j = 0; j < WON2008_N_L_ND; ++j) d[j] = 0.0;
    for (rep = 0; rep < 9; ++rep) {
        tg[rep] = time_rhs(won2008_N_L_rhs, x, d, p, 2000000);
        th[rep] = time_rhs(hw_rhs, x, d, p, 2000000);
    }
    printf("rhs_generated_ns=%.2f\nrhs_handwritten_ns=%.2f\n", median(tg, 9), median(th, 9));
    /* 3. inside the integrator */
    {
        const char *mname[2] = {"rk4", "dopri5"};
        int meth;
        for (meth = 0; meth < 2; ++meth) {
            double wg[5], wh[5];
            long steps = 0, calls = 0;
            for (rep = 0; rep < (meth == 0 ? 3 : 5); ++rep) {
                int w;
                for (w = 0; w < 2; ++w) {
                    static double ymax[WON2008_N_L_NY], ymin[WON2008_N_L_NY], tmx[WON2008_N_L_NY], tmn[WON2008_N_L_NY];
                    static double x0[WON2008_N_L_NX], xf[WON2008_N_L_NX], fx[WON2008_N_L_NX];
                    bg_options o;
                    bg_input in;
                    bg_result r;
                    double t0;
                    bg_default_options(&o);
                    o.method = meth == 0 ? BG_RK4 : BG_DOPRI5;
                    o.h = meth == 0 ? 2e-5 : 0.0;
                    o.n_scan = meth == 0 ? 0 : 3;
                    o.rtol = 1e-6;
                    o.t1 = (double)(n - 1) * 0.01;
                    in.nsamp = n; in.dt = 0.01; in.t0 = 0.0; in.acc = acc;
                    memset(&r, 0, sizeof r);
                    r.peak_max = ymax; r.peak_min = ymin; r.t_max = tmx; r.t_min = tmn; r.x_final = xf; r.fail_x = fx;
                    won2008_N_L_init_state(p, x0);
                    t0 = now();
                    if (bg_integrate(w == 0 ? gm : &hm, &o, &in, p, x0, NULL, &r) != 0) {
                        printf("error=%s\n", r.message);
                        return 1;
                    }
                    if (w == 0) { wg[rep] = now() - t0; steps = r.steps; calls = r.rhs_calls; }
                    else wh[rep] = now() - t0;
                }
            }
            printf("%s_generated_s=%.5f\n%s_handwritten_s=%.5f\n%s_steps=%ld\n%s_rhs_calls=%ld\n", mname[meth],
                   median(wg, meth == 0 ? 3 : 5), mname[meth], median(wh, meth == 0 ? 3 : 5), mname[meth], steps,
                   mname[meth], calls);
        }
    }
    return 0;
}
