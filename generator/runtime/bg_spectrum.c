/* bg_spectrum.c - Nigam & Jennings (1969) exact recursion for linear SDOF response to a
 * piecewise-linear ground acceleration (physics.md section 7.3), over many periods.
 * Units: acceleration m/s^2, periods s, outputs m, m/s, m/s^2. */
#include <math.h>

int bg_nigam_jennings(const double *a, long n, double dt, const double *periods, int nper, double zeta,
                      const int *sub, double *sd, double *sv, double *sa);

int bg_nigam_jennings(const double *a, long n, double dt, const double *periods, int nper, double zeta,
                      const int *sub, double *sd, double *sv, double *sa)
{
    int k;
    for (k = 0; k < nper; ++k) {
        int m = sub[k] > 0 ? sub[k] : 1, j;
        double h = dt / m, w = 2.0 * 3.141592653589793 / periods[k];
        double wd = w * sqrt(1.0 - zeta * zeta), E = exp(-zeta * w * h), S = sin(wd * h), Cc = cos(wd * h);
        double r = zeta / sqrt(1.0 - zeta * zeta);
        double a11 = E * (r * S + Cc), a12 = E * S / wd;
        double a21 = -w / sqrt(1.0 - zeta * zeta) * E * S, a22 = E * (Cc - r * S);
        double t1 = (2.0 * zeta * zeta - 1.0) / (w * w * h), t2 = 2.0 * zeta / (w * w * w * h);
        double b11 = E * ((t1 + zeta / w) * S / wd + (t2 + 1.0 / (w * w)) * Cc) - t2;
        double b12 = -E * (t1 * S / wd + t2 * Cc) - 1.0 / (w * w) + t2;
        double b21 = E * ((t1 + zeta / w) * (Cc - r * S) - (t2 + 1.0 / (w * w)) * (wd * S + zeta * w * Cc)) + 1.0 / (w * w * h);
        double b22 = -E * (t1 * (Cc - r * S) - t2 * (wd * S + zeta * w * Cc)) - 1.0 / (w * w * h);
        double x = 0.0, v = 0.0, xm = 0.0, vm = 0.0, am = 0.0;
        long i;
        for (i = 0; i + 1 < n; ++i) {
            double ai = a[i], da = (a[i + 1] - a[i]) / m;
            for (j = 0; j < m; ++j) {
                double g0 = ai + da * j, g1 = ai + da * (j + 1);
                double xn = a11 * x + a12 * v + b11 * g0 + b12 * g1;
                double vn = a21 * x + a22 * v + b21 * g0 + b22 * g1;
                double acc;
                x = xn;
                v = vn;
                acc = fabs(2.0 * zeta * w * v + w * w * x);
                if (fabs(x) > xm) xm = fabs(x);
                if (fabs(v) > vm) vm = fabs(v);
                if (acc > am) am = acc;
            }
        }
        sd[k] = xm;
        sv[k] = vm;
        sa[k] = am;
    }
    return 0;
}
