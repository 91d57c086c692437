/* bg_spectrum.c - Nigam & Jennings (1969) exact recursion for linear SDOF response to a
 * piecewise-linear ground acceleration (docs/physics.md section 7.3), over many periods.
 * Units: acceleration m/s^2, periods s, outputs m, m/s, m/s^2.
 *
 * Speed (issue 15) without changing a single bit of the results:
 * - periods that share a subdivision count are advanced BG_LANES at a time (independent
 *   recursions interleaved in one loop, so the CPU overlaps their latency); each lane does the
 *   same floating-point operations in the same order as one period alone;
 * - on x86-64 CPUs with AVX2 (checked at run time) four lanes share one 256-bit register
 *   (IEEE multiplies and adds, no fused multiply-add: the same roundings as scalar code);
 * - the quintic peak refinement inside a step runs only when an upper bound of |x| over the
 *   step can beat the running maximum; a skipped refinement could only have returned a value
 *   <= that maximum, so the maximum is unchanged. */
#include <math.h>

#define BG_LANES 16

/* Largest |basis function| on [0, 1] of the quintic Hermite interpolant used by quintic_peak,
   rounded up: H1 = s (1-s)^3 (1+3s) and H4 = s^3 (1-s) (4-3s) peak at 16/81 = 0.197531;
   H2 = s^2 (1-s)^3 / 2 and H5 = s^3 (1-s)^2 / 2 peak at 0.01728. H0 + H3 = 1 with both in
   [0, 1], so |p(s)| <= max(|x0|, |x1|) + h H1max (|v0| + |v1|) + h^2 H2max (|a0| + |a1|). */
#define BG_H1_MAX 0.19754
#define BG_H2_MAX 0.017281
/* Relative margin on the bound, 100x the rounding of the interpolant's evaluation (~1e-14). */
#define BG_BOUND_MARGIN 1e-12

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

/* Recursion coefficients of BG_LANES periods at one sub-step h (s). */
typedef struct {
    double a11[BG_LANES], a12[BG_LANES], a21[BG_LANES], a22[BG_LANES];
    double b11[BG_LANES], b12[BG_LANES], b21[BG_LANES], b22[BG_LANES];
    double zw2[BG_LANES], ww[BG_LANES];
} nj_coef;

static void nj_coefficients(nj_coef *c, int l, double period, double h, double zeta)
{
    double w = 2.0 * 3.141592653589793 / period;
    double wd = w * sqrt(1.0 - zeta * zeta), E = exp(-zeta * w * h), S = sin(wd * h), Cc = cos(wd * h);
    double r = zeta / sqrt(1.0 - zeta * zeta);
    double t1 = (2.0 * zeta * zeta - 1.0) / (w * w * h), t2 = 2.0 * zeta / (w * w * w * h);
    c->a11[l] = E * (r * S + Cc);
    c->a12[l] = E * S / wd;
    c->a21[l] = -w / sqrt(1.0 - zeta * zeta) * E * S;
    c->a22[l] = E * (Cc - r * S);
    c->b11[l] = E * ((t1 + zeta / w) * S / wd + (t2 + 1.0 / (w * w)) * Cc) - t2;
    c->b12[l] = -E * (t1 * S / wd + t2 * Cc) - 1.0 / (w * w) + t2;
    c->b21[l] = E * ((t1 + zeta / w) * (Cc - r * S) - (t2 + 1.0 / (w * w)) * (wd * S + zeta * w * Cc)) + 1.0 / (w * w * h);
    c->b22[l] = -E * (t1 * (Cc - r * S) - t2 * (wd * S + zeta * w * Cc)) - 1.0 / (w * w * h);
    c->zw2[l] = 2.0 * zeta * w;   /* (2 zeta) w, as the single-period loop evaluated it */
    c->ww[l] = w * w;
}

/* One lane's step where x' changes sign: refine the peak of |x| inside it unless
   max(|x0|, |x1|) + h H1max (|v0| + |v1|) + h^2 H2max (|a0| + |a1|) cannot beat xm. */
static void refine_step(const nj_coef *c, int l, double h, double g0, double g1,
                        double x0, double v0, double x1, double v1, double *xm)
{
    double acc0 = -g0 - c->zw2[l] * v0 - c->ww[l] * x0;
    double acc1 = -g1 - c->zw2[l] * v1 - c->ww[l] * x1;
    double b = fmax(fabs(x0), fabs(x1)) + h * BG_H1_MAX * (fabs(v0) + fabs(v1))
             + h * h * BG_H2_MAX * (fabs(acc0) + fabs(acc1));
    if (b * (1.0 + BG_BOUND_MARGIN) > *xm) {
        double xp = fabs(quintic_peak(h, x0, v0, acc0, x1, v1, acc1));
        if (xp > *xm) *xm = xp;
    }
}

/* BG_LANES periods with the same subdivision m, advanced together over the record (portable
   C); sv and sa may be NULL (then only sd is tracked). */
static void nj_lanes(const double *a, long n, int m, double h, const nj_coef *c,
                     double *sd, double *sv, double *sa)
{
    double x[BG_LANES] = {0}, v[BG_LANES] = {0}, xm[BG_LANES] = {0}, vm[BG_LANES] = {0}, am[BG_LANES] = {0};
    long i;
    int j, l;
    for (i = 0; i + 1 < n; ++i) {
        double ai = a[i], da = (a[i + 1] - a[i]) / m;
        for (j = 0; j < m; ++j) {
            double g0 = ai + da * j, g1 = ai + da * (j + 1);
            double xn[BG_LANES], vn[BG_LANES];
            for (l = 0; l < BG_LANES; ++l) {
                xn[l] = c->a11[l] * x[l] + c->a12[l] * v[l] + c->b11[l] * g0 + c->b12[l] * g1;
                vn[l] = c->a21[l] * x[l] + c->a22[l] * v[l] + c->b21[l] * g0 + c->b22[l] * g1;
            }
            for (l = 0; l < BG_LANES; ++l)
                if ((v[l] > 0.0 && vn[l] <= 0.0) || (v[l] < 0.0 && vn[l] >= 0.0))
                    refine_step(c, l, h, g0, g1, x[l], v[l], xn[l], vn[l], &xm[l]);
            for (l = 0; l < BG_LANES; ++l) {
                double ax = fabs(xn[l]), av = fabs(vn[l]), acc = fabs(c->zw2[l] * vn[l] + c->ww[l] * xn[l]);
                x[l] = xn[l];
                v[l] = vn[l];
                xm[l] = ax > xm[l] ? ax : xm[l];
                vm[l] = av > vm[l] ? av : vm[l];
                am[l] = acc > am[l] ? acc : am[l];
            }
        }
    }
    for (l = 0; l < BG_LANES; ++l) {
        sd[l] = xm[l];
        if (sv) sv[l] = vm[l];
        if (sa) sa[l] = am[l];
    }
}

#if defined(__x86_64__) && defined(__GNUC__) && !defined(BG_NO_AVX2)
#define BG_HAVE_AVX2 1
#include <immintrin.h>

/* nj_lanes on 256-bit registers, four lanes each, for CPUs with AVX2 (no FMA: every multiply
   and add rounds as in nj_lanes). The refinement test uses a looser but still valid bound
   that costs fewer operations per step: |a| <= |g| + 2 zeta w |v| + w^2 |x| and
   |x0| + |x1| <= 2 max(|x0|, |x1|), so
   b <= M (1 + 2 h^2 H2max w^2) + (|v0| + |v1|) (h H1max + h^2 H2max 2 zeta w) + h^2 H2max (|g0| + |g1|).
   Steps whose bound can beat the running maximum go to refine_step (the tight bound). */
__attribute__((target("avx2")))
static void nj_lanes_avx2(const double *a, long n, int m, double h, const nj_coef *c, int all_peaks,
                          double *sd, double *sv, double *sa)
{
#define NV (BG_LANES / 4)
    const __m256d zero = _mm256_setzero_pd();
    const __m256d sign = _mm256_set1_pd(-0.0);
    __m256d a11[NV], a12[NV], a21[NV], a22[NV], b11[NV], b12[NV], b21[NV], b22[NV], zw2[NV], ww[NV];
    __m256d cm[NV], cv[NV];
    __m256d x[NV], v[NV], xm[NV], vm[NV], am[NV], ax0[NV], av0[NV];
    const double hh2 = h * h * BG_H2_MAX * (1.0 + BG_BOUND_MARGIN);
    long i;
    int j, q, e;
    for (q = 0; q < NV; ++q) {
        a11[q] = _mm256_loadu_pd(c->a11 + 4 * q);
        a12[q] = _mm256_loadu_pd(c->a12 + 4 * q);
        a21[q] = _mm256_loadu_pd(c->a21 + 4 * q);
        a22[q] = _mm256_loadu_pd(c->a22 + 4 * q);
        b11[q] = _mm256_loadu_pd(c->b11 + 4 * q);
        b12[q] = _mm256_loadu_pd(c->b12 + 4 * q);
        b21[q] = _mm256_loadu_pd(c->b21 + 4 * q);
        b22[q] = _mm256_loadu_pd(c->b22 + 4 * q);
        zw2[q] = _mm256_loadu_pd(c->zw2 + 4 * q);
        ww[q] = _mm256_loadu_pd(c->ww + 4 * q);
        for (e = 0; e < 4; ++e) {
            double w2 = c->ww[4 * q + e], zw = c->zw2[4 * q + e];
            ((double *)&cm[q])[e] = (1.0 + 2.0 * h * h * BG_H2_MAX * w2) * (1.0 + BG_BOUND_MARGIN);
            ((double *)&cv[q])[e] = (h * BG_H1_MAX + h * h * BG_H2_MAX * zw) * (1.0 + BG_BOUND_MARGIN);
        }
        x[q] = v[q] = xm[q] = vm[q] = am[q] = ax0[q] = av0[q] = zero;
    }
    for (i = 0; i + 1 < n; ++i) {
        double ai = a[i], da = (a[i + 1] - a[i]) / m;
        for (j = 0; j < m; ++j) {
            double g0s = ai + da * j, g1s = ai + da * (j + 1);
            __m256d g0 = _mm256_set1_pd(g0s), g1 = _mm256_set1_pd(g1s);
            __m256d gb = _mm256_set1_pd(hh2 * (fabs(g0s) + fabs(g1s)) * (1.0 + BG_BOUND_MARGIN));
            for (q = 0; q < NV; ++q) {
                /* same association as nj_lanes: ((a11 x + a12 v) + b11 g0) + b12 g1 */
                __m256d xn = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(a11[q], x[q]), _mm256_mul_pd(a12[q], v[q])),
                                                         _mm256_mul_pd(b11[q], g0)), _mm256_mul_pd(b12[q], g1));
                __m256d vn = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(a21[q], x[q]), _mm256_mul_pd(a22[q], v[q])),
                                                         _mm256_mul_pd(b21[q], g0)), _mm256_mul_pd(b22[q], g1));
                __m256d ax1 = _mm256_andnot_pd(sign, xn), av1 = _mm256_andnot_pd(sign, vn);
                /* (v > 0 && vn <= 0) || (v < 0 && vn >= 0) */
                __m256d cross = _mm256_or_pd(
                    _mm256_and_pd(_mm256_cmp_pd(v[q], zero, _CMP_GT_OQ), _mm256_cmp_pd(vn, zero, _CMP_LE_OQ)),
                    _mm256_and_pd(_mm256_cmp_pd(v[q], zero, _CMP_LT_OQ), _mm256_cmp_pd(vn, zero, _CMP_GE_OQ)));
                __m256d bound = _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(cm[q], _mm256_max_pd(ax0[q], ax1)),
                                                            _mm256_mul_pd(cv[q], _mm256_add_pd(av0[q], av1))), gb);
                int mask = _mm256_movemask_pd(_mm256_and_pd(cross, _mm256_cmp_pd(bound, xm[q], _CMP_GT_OQ)));
                if (mask) {
                    double xs[4], vs[4], xns[4], vns[4], xms[4];
                    _mm256_storeu_pd(xs, x[q]);
                    _mm256_storeu_pd(vs, v[q]);
                    _mm256_storeu_pd(xns, xn);
                    _mm256_storeu_pd(vns, vn);
                    _mm256_storeu_pd(xms, xm[q]);
                    for (e = 0; e < 4; ++e)
                        if (mask & (1 << e)) refine_step(c, 4 * q + e, h, g0s, g1s, xs[e], vs[e], xns[e], vns[e], &xms[e]);
                    xm[q] = _mm256_loadu_pd(xms);
                }
                x[q] = xn;
                v[q] = vn;
                ax0[q] = ax1;
                av0[q] = av1;
                /* y > x ? y : x is max_pd(y, x) */
                xm[q] = _mm256_max_pd(ax1, xm[q]);
                if (all_peaks) {
                    __m256d acc = _mm256_andnot_pd(sign, _mm256_add_pd(_mm256_mul_pd(zw2[q], vn), _mm256_mul_pd(ww[q], xn)));
                    vm[q] = _mm256_max_pd(av1, vm[q]);
                    am[q] = _mm256_max_pd(acc, am[q]);
                }
            }
        }
    }
    for (q = 0; q < NV; ++q) {
        _mm256_storeu_pd(sd + 4 * q, xm[q]);
        if (all_peaks) {
            _mm256_storeu_pd(sv + 4 * q, vm[q]);
            _mm256_storeu_pd(sa + 4 * q, am[q]);
        }
    }
#undef NV
}
#endif

int bg_spectrum_simd_available(void);

/* 1 when this CPU runs the AVX2 path, 0 otherwise. */
int bg_spectrum_simd_available(void)
{
#ifdef BG_HAVE_AVX2
    return __builtin_cpu_supports("avx2") ? 1 : 0;
#else
    return 0;
#endif
}

int bg_nigam_jennings(const double *a, long n, double dt, const double *periods, int nper, double zeta,
                      const int *sub, double *sd, double *sv, double *sa, int simd);

/* Peaks of relative displacement sd (m), relative velocity sv (m/s) and absolute acceleration
   sa (m/s^2) of a damped SDOF (damping ratio zeta) at each of nper periods (s), under the
   piecewise-linear record a (n samples, m/s^2, step dt s), each sample step split into sub[k]
   sub-steps. sv and sa may both be NULL (only sd is computed). simd: -1 the fastest path this
   CPU has, 0 portable C, 1 AVX2 when available (all give the same bits). Returns 0. */
int bg_nigam_jennings(const double *a, long n, double dt, const double *periods, int nper, double zeta,
                      const int *sub, double *sd, double *sv, double *sa, int simd)
{
    int k = 0, all = sv != 0 && sa != 0;
    int use_simd = simd != 0 && bg_spectrum_simd_available();
    while (k < nper) {
        int m = sub[k] > 0 ? sub[k] : 1, len = 1, l;
        double h = dt / m, osd[BG_LANES], osv[BG_LANES], osa[BG_LANES];
        nj_coef c;
        while (len < BG_LANES && k + len < nper && (sub[k + len] > 0 ? sub[k + len] : 1) == m) ++len;
        /* a short group repeats its last period in the spare lanes (results discarded) */
        for (l = 0; l < BG_LANES; ++l) nj_coefficients(&c, l, periods[k + (l < len ? l : len - 1)], h, zeta);
#ifdef BG_HAVE_AVX2
        if (use_simd)
            nj_lanes_avx2(a, n, m, h, &c, all, osd, osv, osa);
        else
#endif
            nj_lanes(a, n, m, h, &c, osd, all ? osv : 0, all ? osa : 0);
        (void)use_simd;
        for (l = 0; l < len; ++l) {
            sd[k + l] = osd[l];
            if (all) {
                sv[k + l] = osv[l];
                sa[k + l] = osa[l];
            }
        }
        k += len;
    }
    return 0;
}
