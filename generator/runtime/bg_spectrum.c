/* bg_spectrum.c - Nigam & Jennings (1969) exact recursion for linear SDOF response to a
 * piecewise-linear ground acceleration (physics.md section 7.3), over many periods.
 * Units: acceleration m/s^2, periods s, outputs m, m/s, m/s^2. */
#include <math.h>

/* Extremum of the quintic Hermite interpolant of x on a step of length h with x, x', x'' at
   both ends, where x' changes sign: Newton on p'(s) = 0 from the linear guess. */
static double quintic_peak(double h, double x0, double v0, double a0, double x1, double v1, double a1)
{
    double s = v0 / (v0 - v1);
    int it;
    for (it = 0; it < 8; ++it) {
        double s2 = s * s, s3 = s2 * s, s4 = s3 * s;
        double d1 = x0 * (-30 * s2 + 60 * s3 - 30 * s4) + h * v0 * (1 - 18 * s2 + 32 * s3 - 15 * s4)
                  + h * h * a0 * 0.5 * (2 * s - 9 * s2 + 12 * s3 - 5 * s4) + x1 * (30 * s2 - 60 * s3 + 30 * s4)
                  + h * v1 * (-12 * s2 + 28 * s3 - 15 * s4) + h * h * a1 * 0.5 * (3 * s2 - 8 * s3 + 5 * s4);
        double d2 = x0 * (-60 * s + 180 * s2 - 120 * s3) + h * v0 * (-36 * s + 96 * s2 - 60 * s3)
                  + h * h * a0 * 0.5 * (2 - 18 * s + 36 * s2 - 20 * s3) + x1 * (60 * s - 180 * s2 + 120 * s3)
                  + h * v1 * (-24 * s + 84 * s2 - 60 * s3) + h * h * a1 * 0.5 * (6 * s - 24 * s2 + 20 * s3);
        double ds;
        if (d2 == 0.0) break;
        ds = d1 / d2;
        s -= ds;
        if (s < 0.0) s = 0.0;
        if (s > 1.0) s = 1.0;
        if (fabs(ds) < 1e-14) break;
    }
    {
        double s2 = s * s, s3 = s2 * s, s4 = s3 * s, s5 = s4 * s;
        return x0 * (1 - 10 * s3 + 15 * s4 - 6 * s5) + h * v0 * (s - 6 * s3 + 8 * s4 - 3 * s5)
             + h * h * a0 * 0.5 * (s2 - 3 * s3 + 3 * s4 - s5) + x1 * (10 * s3 - 15 * s4 + 6 * s5)
             + h * v1 * (-4 * s3 + 7 * s4 - 3 * s5) + h * h * a1 * 0.5 * (s3 - 2 * s4 + s5);
    }
}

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
                double acc = fabs(2.0 * zeta * w * vn + w * w * xn);
                if ((v > 0.0 && vn <= 0.0) || (v < 0.0 && vn >= 0.0)) {
                    /* the peak of |x| lies inside the step: refine it */
                    double acc0 = -g0 - 2.0 * zeta * w * v - w * w * x;
                    double acc1 = -g1 - 2.0 * zeta * w * vn - w * w * xn;
                    double xp = fabs(quintic_peak(h, x, v, acc0, xn, vn, acc1));
                    if (xp > xm) xm = xp;
                }
                x = xn;
                v = vn;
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
