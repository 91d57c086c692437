/* bg_integrator.c - the shared event integrator of bridgegen (C99). See bg_integrator.h. */
#if !defined(_POSIX_C_SOURCE) && !defined(_WIN32)
#define _POSIX_C_SOURCE 199309L   /* clock_gettime(CLOCK_MONOTONIC) */
#endif
#include <float.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bg_integrator.h"

/* GCC's -O2 vectorises only loops of a known trip count: let it vectorise the stage loops
   (element-wise, so the results are bit for bit those of the scalar loops) */
#if defined(__GNUC__) && !defined(__clang__) && !defined(__INTEL_COMPILER)
#define BG_VEC __attribute__((optimize("tree-loop-vectorize", "vect-cost-model=cheap")))
#else
#define BG_VEC
#endif
/* The element-wise loops of a step (stages, error, dense output, finite checks) also built for
   AVX2, the CPU's choice at load time (GCC's function clones, glibc's ifunc): four doubles per
   instruction instead of two. The same operations on each element in the same order, no fused
   multiply-add (-ffp-contract=off; AVX2 has none), so the same results bit for bit as the
   baseline x86-64 clone (a test builds both and compares). BG_NO_WIDE turns it off. */
#if defined(__GNUC__) && !defined(__clang__) && !defined(__INTEL_COMPILER) && defined(__x86_64__) && \
    defined(__linux__) && defined(__GLIBC__) && !defined(BG_NO_WIDE)
#define BG_WIDE __attribute__((target_clones("avx2", "default")))
#else
#define BG_WIDE
#endif
/* a small helper of a per-step loop kept in line (the call's spills cost as much as its body) */
#if defined(__GNUC__)
#define BG_INLINE static inline __attribute__((always_inline))
#else
#define BG_INLINE static inline
#endif

#define BG_LIN_LANES 4           /* the distinct linear rows padded to a multiple of this with empty rows
                                    (lin_order): lin_terms and lin_ends run whole vectors, no remainder */
#define BG_SEG_MAX 16            /* input_at keeps the record interval of models of up to this many supports */

typedef struct {
    const bg_model *m;
    const bg_options *o;
    const bg_input *in;
    const double *p;
    bg_result *r;
    bg_rhs_fn rhs;                    /* m->rhs, or m->rhs_dynamic when the energy is not tracked */
    bg_rhs_ws_fn rhs_ws;              /* its memo variant (m->rhs_ws, m->rhs_dynamic_ws; NULL: none) */
    bg_outputs_ws_fn outputs_ws;      /* m->outputs_ws (NULL: none) */
    double *ws;                       /* m->nws: their workspace, NaN at the start of the run */
    int nx, nd, ng, ny, nu, nsup, nscan;
    double *u, *uz, *vcum, *dcum;
    double *x, *d, *f0, *x1, *f1, *xe, *xi, *tmp;
    double *eq;                       /* nx: the scaled errors of a DOPRI5 step (dopri5_step) */
    double *k[7];
    double *rr[5];
    double *g0, *g1, *ge, *gi, *gA, *gB;
    double *gS, tS;                   /* the guards at the last interior scan point of the previous
                                         accepted step and its time (NaN: none, e.g. after an event) */
    int *newk;                        /* ng: the guards armed at the current scan point (find_event) */
    double *y, *yprev, *ypp;
    double *yv;                       /* ny: the outputs at a parabola's vertex (peak_point) */
    int vtx_ok;                       /* the current step's interpolant holds the samples' times (peaks_dense) */
    double vtx_hi;                    /* ... up to this theta (1; an event's: its theta) */
    /* With sampled peaks: the previous accepted step's interpolant (DOPRI5: its start state and
       dense coefficients; RK4: its start state and rate, fprev, for its cubic Hermite; rotated in
       at step_accept, no copy), where a vertex between samples that lies in that step is
       evaluated. The current step's polynomial extrapolated back read a contact force peak 1.1e-5
       low at rtol 1e-8 (DOPRI5, red team); under RK4 it read a restrainer's force 0.78 kN above
       its yield force of 300 kN, a value the run never took (red team, dt 0.01 s: the vertex 0.83
       of a step before an unload's restart, on the new segment's first step continued back). */
    double *xprev, *fprev, *rrp[5], t_prev, h_prev;
    int prev_ok;
    int seg_end;                      /* the sample peak_point takes is the last of a mode segment (an event's) */
    double tp, tpp;
    long nhist;
    long peak_stride, since_peak;
    unsigned char *armed, *due, *loc_armed;
    unsigned char *zs;                /* ng: a zero-start guard armed by the grazing probe of find_event */
    int zs_any;                       /* some zs is set (cleared by the next scan) */
    double *zs_a, *zs_ga, *zs_b, *zs_gb;  /* ng each: its bracket (theta) and the guard there */
    double t, h;
    long next_out;
    /* peaks: tracked outputs split into linear (Hermite at step ends) and the others (sampled) */
    int nlin, nnl, nlu;               /* tracked linear and other outputs; distinct linear rows */
    int *pk_lin, *pk_nl;              /* output indices */
    int nlz, *lin_col, *lin_idx;      /* the nonzero coefficients C of the linear ones: state, output */
    int *lin_ptr;                     /* nlu + 1: row j of C is lin_col/lin_c[lin_ptr[j] .. lin_ptr[j+1]) */
    int *lin_urow;                    /* nlin: the distinct row of each tracked linear output */
    double *lpk;                      /* 4 nlu: running max, min, t_max, t_min of the distinct rows (by block) */
    long *lin_flag;                   /* nlu: lin_ends' answer per distinct row (1: solve its step's cubic) */
    /* the distinct rows numbered by their number of terms, most first (lin_order): term k of the
       rows that have more than k terms, ell_n[k] of them (the first ones), by column (lin_eval) */
    int ell_k, *ell_n, *ell_col;
    double *ell_c;
    int nluz, *lin_usup, *lin_uidx;   /* support-displacement coefficients (flag 2): support, output */
    double *lin_uc;
    double *lin_c, *lin_c0;           /* coefficients (output unit per state unit) and offsets */
    double *ly, *lyd, *ly1, *lyd1;    /* linear outputs and rates at the step start and end */
    /* error norm: weight 1 or 0 per state (energy states excluded), number of weighted states */
    double *ew;
    int nctrl, nint;                  /* weighted states; states integrated (see rk4_step) */
    int nstg, nerr;                   /* the stage states' length (the trailing energy quadratures, which no
                                         rate reads, need none) and the scaled errors' (to the last weighted state) */
    int *ectl, nectl;                 /* the weighted states among the first nint (the error norm's loop) */
    int dense_ready;                  /* the dense-output coefficients of the current step are set */
    int seg_keep;                     /* at most BG_SEG_MAX supports: input_at keeps the interval of its last call */
    double seg_lo, seg_hi;            /* record interval [lo, hi) of the last input_at (s) */
    /* each support's acceleration at seg_lo and its slope (m/s^2, m/s^3), and for a multi-support
       model its velocity and displacement there (m/s, m) */
    double seg_a0[BG_SEG_MAX], seg_sl[BG_SEG_MAX], seg_v0[BG_SEG_MAX], seg_d0[BG_SEG_MAX];
    /* guards affine in x (every guard flagged by the model): g_k = c0 + C_k x in the current mode,
       the rows cached per (guard, mode value) in a pool; on the step's interpolant each guard is
       a quartic in theta (monomial coefficients gp[5 k .. 5 k + 4]) */
    int gfast;                        /* every guard is linear: interior scans in closed form */
    int *gl_off, *gl_cnt;             /* ng * BG_MAX_MODES: pool offset and length of a row (-1: none) */
    double *gl_c0;                    /* ng * BG_MAX_MODES offsets */
    int gl_nz, gl_cap, *gl_idx;       /* the pool: state index and coefficient */
    int gl_hi;                        /* 1 + the largest state index in the pool */
    double *gl_c;
    int *gl_row;                      /* ng: the row of each guard in the current step (index into gl_off) */
    double *gl_ca;                    /* the pool's |coefficients| (quiet_step's bound) */
    int gl_ver;                       /* counts the reads of gl_row (gl_rows) */
    int ga_ver, ga_n, *ga_k, *ga_off, *ga_cnt;  /* quiet_step's table of the rows of gl_ver: the guards that are
                                         not a positive constant (an element's inactive slot), in order */
    double *ga_c0a;                   /* ... their |c0| */
    double *gp;                       /* 5 ng polynomial coefficients of the current step */
    int gp_ready;                     /* the polynomials of the current step: 1 all set, 0 not all yet, -1 failed */
    unsigned gp_step, *gp_stamp;           /* the step's number; ng: the step whose polynomial gp holds (lazy: gpoly_need) */
    int ncand, *cand, *cand_all;      /* the guards the step's scan reads (find_event): cand[0 .. ncand); cand_all 0 .. ng-1 */
    int *cand_buf;                    /* ng: the candidates of a partly quiet step (quiet_step) */
    int gl_valid;                     /* gl_row holds the rows of the current modes */
    double *dev, *xS, *xN;            /* nx: per state, a bound of the step's interpolant's distance from its
                                         chord, and the interpolated state at the last scan point of the last
                                         quiet step (xN: the current step's, swapped in when it is quiet) */
    int gS_lazy;                      /* gS is to be read from xS (the last step was quiet) */
    int g_rate_ok;                    /* gA holds the guards' rates at the restart (breakaway) */
    double loc_unc;                   /* s: the located event's time uncertainty, 0 when refine
                                         converged (sign_dt; kept for every restart at its instant) */
    /* bounded runs: work done since the last read of the clock (model calls), the stop found by
       a poll inside a step (0: none; BG_ERR_INTERRUPTED or BG_ERR_WALLTIME) */
    long work;
    int halt, wall_on;
    double wall0, wall_el;
    /* the driver: the step the control proposes (s), t1, the step budget, the rhs calls at the
       last poll, RK4 grid points passed, events at the current instant */
    double hnat, t1;
    long budget, rhs_seen, ngrid;
    int cascade;
    /* m->outputs_nl_ws when every sampled output (pk_nl) is one it writes (y_linear 0), else NULL */
    bg_outputs_ws_fn outputs_nl_ws;
} W;

int bg_version(void) { return BG_INTEGRATOR_VERSION; }

/* calloc that never asks for 0 bytes (a NULL would read as out of memory) */
static void *zalloc(size_t n, size_t s) { return calloc(n > 0 ? n : 1, s); }

/* DOPRI5 step-size control (Hairer, Norsett & Wanner) */
#define BG_SAFETY 0.9            /* safety factor on the optimal step */
#define BG_FAC_MIN 0.2           /* smallest step ratio after an accepted or rejected step */
#define BG_FAC_MAX 5.0           /* largest step ratio after an accepted step */
#define BG_FAC_NONFINITE 0.25    /* step ratio after a non-finite stage */
#define BG_H0_FLOOR 1e-6         /* s: hinit's first guess when the state or its rate is ~0 */

/* tolerances of the time bookkeeping and of event location (all relative unless stated) */
#define BG_T_END_REL 1e-12       /* the run ends within this of t1 (relative to |t1| + 1 s) */
#define BG_STOP_SNAP 1e-9        /* a time within this many sample intervals of a record sample is on it */
#define BG_STOP_MIN 1e-12        /* a record sample closer than this many intervals is skipped */
#define BG_OUT_SNAP 1e-9         /* an output sample within this many out_dt of a step end belongs to it */
#define BG_RK4_GRID_SNAP 1e-9    /* an RK4 grid point within this many steps is reached */
#define BG_RK4_END_REL 1e-12     /* RK4: a step ending within this many steps of t1 is the last */
#define BG_EVENT_PEAK_REL 1e-12  /* peaks before an event are sampled up to theta (1 - this) */
#define BG_ILLINOIS_MAXIT 100    /* Illinois iterations on the interpolant */
#define BG_ILLINOIS_TOL_MIN 1e-15/* smallest theta tolerance of Illinois */
#define BG_NEWTON_MAXIT 4        /* Newton iterations on the step map */
#define BG_RETARGET_MAX 3        /* guards located in turn when the step map puts another one first */
#define BG_WIDEN_MAXIT 2         /* further ones per bracket widening (refine) */
#define BG_NEWTON_FD 1e-6        /* theta half-width of the guard rate's central difference */
#define BG_TINY_POSITIVE 1e-300  /* stands in for a guard value of exactly 0 at the left end */
#define BG_SIGN_DT 1e-9          /* s: a restart guard that its rate brings back to 0 within this is on its surface */
#define BG_LOC_UNC_MAX 1e-7      /* s: the largest event-time uncertainty sign_dt widens by (x10) */
#define BG_SIGN_ULPS 64.0        /* ... and one within this many rounding units of its terms (breakaway()) */
#define BG_SIGN_FD 1e-6          /* step (in units of the last step) of the guard rate's forward difference */
#define BG_GRAZE_PROBES 40       /* probes th1 2^-i, i = 1..this, of a zero-start guard (find_event) */
#define BG_HERMITE_SLACK 1e-12   /* relative room for the rounding of a Hermite's value (a few 1e-16) */

/* Stop request (Ctrl-C): set by bg_request_stop(), polled once per step. */
static volatile sig_atomic_t bg_stop_flag = 0;

void bg_request_stop(void) { bg_stop_flag = 1; }
void bg_clear_stop(void) { bg_stop_flag = 0; }

/* A monotonic clock (s); 0 where none is available (the wall-clock limit then never fires). */
static double wall_now(void)
{
#if defined(CLOCK_MONOTONIC)
    struct timespec ts;
    if (clock_gettime(CLOCK_MONOTONIC, &ts) == 0) return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
    return 0.0;
#else
    return (double)clock() / (double)CLOCKS_PER_SEC;
#endif
}

/* The bounds a run checks by the work it does, not by its steps: one unit per model call (rhs,
   guards, outputs). Called in every loop whose trip count the options set (the scan points of
   a step, sampled outputs) and once per step: returns 1 and sets w->halt when bg_request_stop()
   was called or, every BG_WALL_CHECK_WORK units, when the clock is past max_wall. A step that
   calls it and sees 1 is abandoned: the run stops at the last accepted step. */
static int halted_check(W *w)
{
    if (bg_stop_flag) { w->halt = BG_ERR_INTERRUPTED; return 1; }
    w->work = 0;
    w->wall_el = wall_now() - w->wall0;
    if (w->wall_el > w->o->max_wall) { w->halt = BG_ERR_WALLTIME; return 1; }
    return 0;
}

/* the cheap part in line: the flag, and the work counter when there is a wall-clock limit */
#define halted(w, units) ((bg_stop_flag || ((w)->wall_on && ((w)->work += (units)) >= BG_WALL_CHECK_WORK)) && \
                          halted_check(w))

/* The step budget of a run (attempted steps); see bg_integrator.h. */
static long step_budget(const bg_options *o)
{
    double span = o->t1 - o->t0, n;
    if (o->max_steps > 0) return o->max_steps;
    if (!(span > 0.0)) span = 0.0;
    if (o->method == BG_RK4) n = BG_RK4_BUDGET_FACTOR * ceil(span / o->h);
    else n = ceil(span / (o->h_floor > 0.0 ? o->h_floor : BG_H_FLOOR));
    n += BG_STEP_BUDGET_MARGIN;
    if (!(n < BG_MAX_STEPS_CAP)) n = BG_MAX_STEPS_CAP;
    return (long)n;
}

void bg_default_options(bg_options *o)
{
    o->method = BG_DOPRI5;
    o->t0 = 0.0;
    o->t1 = 0.0;
    o->h = 0.0;
    o->rtol = BG_DEFAULT_RTOL;
    o->atol = BG_DEFAULT_ATOL_PER_RTOL * BG_DEFAULT_RTOL;
    o->hmax = 0.0;
    o->hmin = BG_DEFAULT_HMIN;
    o->n_scan = BG_DEFAULT_N_SCAN;
    o->max_cascade = BG_DEFAULT_MAX_CASCADE;
    o->max_steps = 0;
    o->out_dt = 0.0;
    o->event_tol = BG_DEFAULT_EVENT_TOL;
    o->max_wall = 0.0;
    o->h_floor = 0.0;
    o->energy_err = 2;           /* energy integrated, out of the error norm: the response does not depend on it */
}

/* ---------------------------------------------------------------- input ---------------- */

/* The record interval [t0 + i dt, t0 + (i + 1) dt) that holds t, judged by those computed times
   (so that a time on a sample belongs to one interval whichever way it is reached); -1 before
   the record, nsamp - 1 or more at and after its last sample. */
static long seg_index(const bg_input *in, double t)
{
    double sx = (t - in->t0) / in->dt;
    long i;
    if (!(sx >= 0.0)) return -1;
    if (sx >= (double)in->nsamp) return in->nsamp;
    i = (long)floor(sx);
    if (i > 0 && t < in->t0 + (double)i * in->dt) i--;
    else if (t >= in->t0 + (double)(i + 1) * in->dt) i++;
    return i;
}

/* The ground input u at t. One formula: in the record interval i that holds t (seg_index), with
   tau = t - (t0 + i dt) and the slope sl = (a[i+1] - a[i]) / dt, the acceleration a[i] + sl tau
   (linear between samples; the last sample's value at its time, 0 after), and for multi-support
   models its exact integrals (velocity, displacement) from the sums at the samples. A model of
   at most BG_SEG_MAX supports (w->seg_keep) keeps the interval of the last call and its values at
   the interval's start (DOPRI5 steps stop at the samples, so a whole step reads one; input_keep):
   the same numbers, without the division and the search (issue 25: a plan model's pair x, y,
   two supports with their integrals, read the record 20 M instructions a run, 12 % of it, where
   the chain's one kept interval cost 0.5). */
static void input_keep(W *w, double t)
{
    int s, ns = w->nsup;
    double tau = t - w->seg_lo;
    for (s = 0; s < ns; ++s) {
        double a0 = w->seg_a0[s], sl = w->seg_sl[s];
        w->u[s] = a0 + sl * tau;
        if (w->m->multi) {
            double v0 = w->seg_v0[s];
            w->u[ns + s] = v0 + a0 * tau + 0.5 * sl * tau * tau;
            w->u[2 * ns + s] = w->seg_d0[s] + v0 * tau + 0.5 * a0 * tau * tau + sl * tau * tau * tau / 6.0;
        }
    }
}

static void input_seg(W *w, double t)
{
    const bg_input *in = w->in;
    int s, ns = w->nsup;
    long i, n = in->nsamp;
    i = (n > 0 && in->acc) ? seg_index(in, t) : -1;
    if (w->seg_keep && i >= 0 && i < n - 1) {
        w->seg_lo = in->t0 + (double)i * in->dt;
        w->seg_hi = in->t0 + (double)(i + 1) * in->dt;
        for (s = 0; s < ns; ++s) {
            w->seg_a0[s] = in->acc[i * ns + s];
            w->seg_sl[s] = (in->acc[(i + 1) * ns + s] - in->acc[i * ns + s]) / in->dt;
            if (w->m->multi) { w->seg_v0[s] = w->vcum[i * ns + s]; w->seg_d0[s] = w->dcum[i * ns + s]; }
        }
        input_keep(w, t);
        return;
    }
    for (s = 0; s < ns; ++s) {
        double a = 0.0, v = 0.0, dd = 0.0;
        if (i < 0) {
            /* before the record, or no record: at rest */
        } else if (i >= n - 1) {
            double tau = t - (in->t0 + (double)(n - 1) * in->dt);
            a = (tau <= 0.0) ? in->acc[(n - 1) * ns + s] : 0.0;
            v = w->vcum[(n - 1) * ns + s];
            dd = w->dcum[(n - 1) * ns + s] + v * tau;
        } else {
            double tau = t - (in->t0 + (double)i * in->dt);
            double a0 = in->acc[i * ns + s], a1 = in->acc[(i + 1) * ns + s];
            double sl = (a1 - a0) / in->dt;
            double v0 = w->vcum[i * ns + s], d0 = w->dcum[i * ns + s];
            a = a0 + sl * tau;
            v = v0 + a0 * tau + 0.5 * sl * tau * tau;
            dd = d0 + v0 * tau + 0.5 * a0 * tau * tau + sl * tau * tau * tau / 6.0;
        }
        w->u[s] = a;
        if (w->m->multi) {
            w->u[ns + s] = v;
            w->u[2 * ns + s] = dd;
        }
    }
}

/* the interval of the last call in line (the rest, a call: no registers saved on the common path) */
static inline void input_at(W *w, double t)
{
    if (w->seg_keep && t >= w->seg_lo && t < w->seg_hi) {
        if (w->nsup == 1 && !w->m->multi) w->u[0] = w->seg_a0[0] + w->seg_sl[0] * (t - w->seg_lo);
        else input_keep(w, t);
        return;
    }
    input_seg(w, t);
}

static double next_stop(W *w, double t)
{
    const bg_input *in = w->in;
    double sx, ts;
    long i;
    if (in->nsamp <= 1) return HUGE_VAL;
    sx = (t - in->t0) / in->dt;
    if (sx < 0.0) return in->t0;
    i = (long)floor(sx + BG_STOP_SNAP) + 1;
    if (i > in->nsamp - 1) return HUGE_VAL;
    ts = in->t0 + (double)i * in->dt;
    if (ts - t < BG_STOP_MIN * in->dt) ts += in->dt;
    return ts;
}

/* ---------------------------------------------------------------- failures ------------- */

static int fail(W *w, int code, const char *fn, double t, const double *x, const char *msg)
{
    bg_result *r = w->r;
    r->status = code;
    r->fail_t = t;
    if (r->fail_x && x) memcpy(r->fail_x, x, sizeof(double) * (size_t)w->nx);
    strncpy(r->fail_fn, fn, sizeof(r->fail_fn) - 1);
    r->fail_fn[sizeof(r->fail_fn) - 1] = '\0';
    snprintf(r->message, sizeof(r->message), "%s", msg);
    return code;
}

/* The stop found by halted(): reported at the last accepted time and state (w->t, w->x). */
static int stop_run(W *w)
{
    char msg[200];
    if (w->halt == BG_ERR_INTERRUPTED)
        snprintf(msg, sizeof msg, "interrupted at t = %.9g s after %ld steps", w->t, w->r->steps);
    else
        snprintf(msg, sizeof msg, "wall-clock limit of %.3g s exceeded at t = %.9g s (%.3g s elapsed, %ld steps)",
                 w->o->max_wall, w->t, w->wall_el, w->r->steps);
    return fail(w, w->halt, "bg_integrate", w->t, w->x, msg);
}

/* 1 when every v[i] is finite. The plain sum first (the generated rhs's test): it is finite when
   every value is, and none so large that the sum overflows (a non-finite value makes it inf or
   NaN); only when it is not, v[i] * 0, 0 for a finite value and NaN otherwise, decides. Summed in
   four lanes, not one chain of n dependent additions (the order changes no decision). Issue 26:
   one addition per value instead of a product and an addition (RK4 at 2e-5 s over the reference
   record: finite_vec2 198 -> 161 M instructions). */
BG_WIDE BG_VEC static int finite_vec(const double *restrict v, int n)
{
    int i;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    for (i = 0; i + 4 <= n; i += 4) {
        s0 += v[i];
        s1 += v[i + 1];
        s2 += v[i + 2];
        s3 += v[i + 3];
    }
    for (; i < n; ++i) s0 += v[i];
    s0 += s1 + s2 + s3;
    if (s0 * 0.0 == 0.0) return 1;
    s0 = s1 = s2 = s3 = 0.0;
    for (i = 0; i + 4 <= n; i += 4) {
        s0 += v[i] * 0.0;
        s1 += v[i + 1] * 0.0;
        s2 += v[i + 2] * 0.0;
        s3 += v[i + 3] * 0.0;
    }
    for (; i < n; ++i) s0 += v[i] * 0.0;
    return s0 + s1 + s2 + s3 == 0.0;
}

/* finite_vec of a and b (n each) in one pass: the plain sum of both first, then, when it is not
   finite, a[i] * 0 + b[i] * 0, NaN when either is not finite */
BG_WIDE BG_VEC static int finite_vec2(const double *restrict a, const double *restrict b, int n)
{
    int i;
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0;
    for (i = 0; i + 4 <= n; i += 4) {
        s0 += a[i] + b[i];
        s1 += a[i + 1] + b[i + 1];
        s2 += a[i + 2] + b[i + 2];
        s3 += a[i + 3] + b[i + 3];
    }
    for (; i < n; ++i) s0 += a[i] + b[i];
    s0 += s1 + s2 + s3;
    if (s0 * 0.0 == 0.0) return 1;
    s0 = s1 = s2 = s3 = 0.0;
    for (i = 0; i + 4 <= n; i += 4) {
        s0 += a[i] * 0.0 + b[i] * 0.0;
        s1 += a[i + 1] * 0.0 + b[i + 1] * 0.0;
        s2 += a[i + 2] * 0.0 + b[i + 2] * 0.0;
        s3 += a[i + 3] * 0.0 + b[i + 3] * 0.0;
    }
    for (; i < n; ++i) s0 += a[i] * 0.0 + b[i] * 0.0;
    return s0 + s1 + s2 + s3 == 0.0;
}

/* The rhs at (t, x) with the input w->u as set for t (eval_f; RK4's third stage, at the time of
   its second) */
static inline int eval_f_set(W *w, double t, const double *x, double *out)
{
    w->r->rhs_calls++;
    if (w->rhs_ws) return w->rhs_ws(t, x, w->d, w->p, w->u, out, w->ws);
    return w->rhs(t, x, w->d, w->p, w->u, out);
}

static inline int eval_f(W *w, double t, const double *x, double *out)
{
    input_at(w, t);
    return eval_f_set(w, t, x, out);
}

/* The outputs at (t, x) in the current modes with the input w->u as set (its memo variant when the
   model has one: the same values). */
static int eval_y(W *w, double t, const double *x, double *y)
{
    if (w->outputs_ws) return w->outputs_ws(t, x, w->d, w->p, w->u, y, w->ws);
    return w->m->outputs(t, x, w->d, w->p, w->u, y);
}

/* The outputs at (t, x) where only the sampled ones (pk_nl) are read (peaks inside a step): the
   model's outputs_nl_ws when it has one (the same values in those slots, the others not written),
   else eval_y. */
static int eval_y_nl(W *w, double t, const double *x, double *y)
{
    if (w->outputs_nl_ws) return w->outputs_nl_ws(t, x, w->d, w->p, w->u, y, w->ws);
    return eval_y(w, t, x, y);
}

static int eval_g(W *w, double t, const double *x, double *g)
{
    if (w->ng == 0) return 0;
    input_at(w, t);
    return w->m->guards(t, x, w->d, w->p, w->u, g);
}

/* ---------------------------------------------------------------- steps ---------------- */

/* The stage loops run over the first w->nint states: all of them, or, when the energy states
   are not tracked, up to the last state that is not an energy quadrature (the trailing energy
   states then stay at their initial values). Pointers are restrict: the buffers never overlap. */
#define BG_R double *restrict
#define BG_CR const double *restrict

BG_WIDE BG_VEC static int rk4_step(W *w, double h, double *xout_)
{
    int i, rc, n = w->nint, ns = w->nstg;
    double t = w->t;
    BG_R k2 = w->k[1];
    BG_R k3 = w->k[2];
    BG_R k4 = w->k[3];
    BG_R tmp = w->tmp;
    BG_R xout = xout_;
    BG_CR x = w->x;
    BG_CR k1 = w->f0;
    for (i = 0; i < ns; ++i) tmp[i] = x[i] + 0.5 * h * k1[i];
    if ((rc = eval_f(w, t + 0.5 * h, tmp, k2)) != 0) return rc;
    for (i = 0; i < ns; ++i) tmp[i] = x[i] + 0.5 * h * k2[i];
    if ((rc = eval_f_set(w, t + 0.5 * h, tmp, k3)) != 0) return rc;     /* the input of k2's time */
    for (i = 0; i < ns; ++i) tmp[i] = x[i] + h * k3[i];
    if ((rc = eval_f(w, t + h, tmp, k4)) != 0) return rc;
    for (i = 0; i < n; ++i) xout[i] = x[i] + h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    return 0;
}

/* Dormand-Prince 5(4) coefficients (Hairer, Norsett & Wanner, DOPRI5). */
static const double
    c2 = 0.2, c3 = 0.3, c4 = 0.8, c5 = 8.0 / 9.0,
    a21 = 0.2,
    a31 = 3.0 / 40.0, a32 = 9.0 / 40.0,
    a41 = 44.0 / 45.0, a42 = -56.0 / 15.0, a43 = 32.0 / 9.0,
    a51 = 19372.0 / 6561.0, a52 = -25360.0 / 2187.0, a53 = 64448.0 / 6561.0, a54 = -212.0 / 729.0,
    a61 = 9017.0 / 3168.0, a62 = -355.0 / 33.0, a63 = 46732.0 / 5247.0, a64 = 49.0 / 176.0,
    a65 = -5103.0 / 18656.0,
    a71 = 35.0 / 384.0, a73 = 500.0 / 1113.0, a74 = 125.0 / 192.0, a75 = -2187.0 / 6784.0,
    a76 = 11.0 / 84.0,
    e1 = 71.0 / 57600.0, e3 = -71.0 / 16695.0, e4 = 71.0 / 1920.0, e5 = -17253.0 / 339200.0,
    e6 = 22.0 / 525.0, e7 = -1.0 / 40.0,
    dd1 = -12715105075.0 / 11282082432.0, dd3 = 87487479700.0 / 32700410799.0,
    dd4 = -10690763975.0 / 1880347072.0, dd5 = 701980252875.0 / 199316789632.0,
    dd6 = -1453857185.0 / 822651844.0, dd7 = 69997945.0 / 29380423.0;

/* The stage combinations of a DOPRI5 step and its scaled errors, element-wise over n states. Each
   is a function of restrict parameters: GCC honours restrict on parameters, not on local pointers
   read from the work struct, and either versions a loop of this many arrays with run-time alias
   tests or, past six of them, gives up vectorising it. */
BG_WIDE BG_VEC static void stage2(int n, BG_R o, BG_CR x, double h, BG_CR k1)
{
    int i;
    for (i = 0; i < n; ++i) o[i] = x[i] + h * a21 * k1[i];
}

BG_WIDE BG_VEC static void stage3(int n, BG_R o, BG_CR x, double h, BG_CR k1, BG_CR k2)
{
    int i;
    for (i = 0; i < n; ++i) o[i] = x[i] + h * (a31 * k1[i] + a32 * k2[i]);
}

BG_WIDE BG_VEC static void stage4(int n, BG_R o, BG_CR x, double h, BG_CR k1, BG_CR k2, BG_CR k3)
{
    int i;
    for (i = 0; i < n; ++i) o[i] = x[i] + h * (a41 * k1[i] + a42 * k2[i] + a43 * k3[i]);
}

BG_WIDE BG_VEC static void stage5(int n, BG_R o, BG_CR x, double h, BG_CR k1, BG_CR k2, BG_CR k3, BG_CR k4)
{
    int i;
    for (i = 0; i < n; ++i) o[i] = x[i] + h * (a51 * k1[i] + a52 * k2[i] + a53 * k3[i] + a54 * k4[i]);
}

BG_WIDE BG_VEC static void stage6(int n, BG_R o, BG_CR x, double h, BG_CR k1, BG_CR k2, BG_CR k3, BG_CR k4, BG_CR k5)
{
    int i;
    for (i = 0; i < n; ++i)
        o[i] = x[i] + h * (a61 * k1[i] + a62 * k2[i] + a63 * k3[i] + a64 * k4[i] + a65 * k5[i]);
}

BG_WIDE BG_VEC static void stage7(int n, BG_R o, BG_CR x, double h, BG_CR k1, BG_CR k3, BG_CR k4, BG_CR k5, BG_CR k6)
{
    int i;
    for (i = 0; i < n; ++i)
        o[i] = x[i] + h * (a71 * k1[i] + a73 * k3[i] + a74 * k4[i] + a75 * k5[i] + a76 * k6[i]);
}

/* The scaled error of each state, q = e / (atol + rtol max(|x|, |xout|)). The larger of |x| and
   |xout| by a comparison, not fmax(): GCC calls libm's fmax on x86-64 (NaN rules), and the call
   spilled every pointer of the loop to the stack (issue 26: 45 % of the step). The same value for
   finite states; a non-finite xout rejects the step through the rhs code of f7 whatever the norm. */
BG_WIDE BG_VEC static void scaled_err(int n, BG_R q, BG_CR x, BG_CR xout, double h, double atol, double rtol, BG_CR k1,
                              BG_CR k3, BG_CR k4, BG_CR k5, BG_CR k6, BG_CR f7)
{
    int i;
    for (i = 0; i < n; ++i) {
        double e = h * (e1 * k1[i] + e3 * k3[i] + e4 * k4[i] + e5 * k5[i] + e6 * k6[i] + e7 * f7[i]);
        double ax = fabs(x[i]), bx = fabs(xout[i]);
        q[i] = e / (atol + rtol * (ax > bx ? ax : bx));
    }
}

/* One DOPRI5 step of size h from (w->t, w->x) with k1 = w->f0. Writes xout, the stages,
   k7 = f(t+h, xout) into f7 (when f7 != NULL: the event location's trial steps need no k7) and
   the error norm into *err (when err != NULL; needs f7): the RMS of the scaled errors of the
   weighted states, their squares summed in the order of the states (weight 1: the product by it,
   exact, is left out). */
static int dopri5_step(W *w, double h, double *xout, double *f7, double *err)
{
    int rc, n = w->nint, ns = w->nstg;
    double t = w->t, *tmp = w->tmp;
    const double *x = w->x, *k1 = w->f0;
    double *k2 = w->k[1], *k3 = w->k[2], *k4 = w->k[3], *k5 = w->k[4], *k6 = w->k[5];
    stage2(ns, tmp, x, h, k1);
    if ((rc = eval_f(w, t + c2 * h, tmp, k2)) != 0) return rc;
    stage3(ns, tmp, x, h, k1, k2);
    if ((rc = eval_f(w, t + c3 * h, tmp, k3)) != 0) return rc;
    stage4(ns, tmp, x, h, k1, k2, k3);
    if ((rc = eval_f(w, t + c4 * h, tmp, k4)) != 0) return rc;
    stage5(ns, tmp, x, h, k1, k2, k3, k4);
    if ((rc = eval_f(w, t + c5 * h, tmp, k5)) != 0) return rc;
    stage6(ns, tmp, x, h, k1, k2, k3, k4, k5);
    if ((rc = eval_f(w, t + h, tmp, k6)) != 0) return rc;
    stage7(n, xout, x, h, k1, k3, k4, k5, k6);
    if (!f7) return 0;
    if ((rc = eval_f(w, t + h, xout, f7)) != 0) return rc;
    if (err) {
        int i;
        double s = 0.0;
        const double *q = w->eq;
        scaled_err(w->nerr, w->eq, x, xout, h, w->o->atol, w->o->rtol, k1, k3, k4, k5, k6, f7);
        if (w->nectl < n) {
            const int *ectl = w->ectl;
            for (i = 0; i < w->nectl; ++i) s += q[ectl[i]] * q[ectl[i]];
        } else {
            for (i = 0; i < n; ++i) s += q[i] * q[i];
        }
        *err = sqrt(s / (double)w->nctrl);
    }
    return 0;
}

/* The dense-output coefficients of a DOPRI5 step (n states): r1..r4 of
   x(theta) = x + theta (r1 + s (r2 + theta (r3 + s r4))), s = 1 - theta.
   The arrays are restrict parameters: GCC 12 honours restrict on parameters, not on local pointers
   read from the work struct, and gives up vectorising a loop of this many arrays then. */
BG_WIDE BG_VEC static void dense_coeffs(int n, double h, BG_CR x, BG_CR x1, BG_CR f0, BG_CR f1, BG_CR k3, BG_CR k4,
                                BG_CR k5, BG_CR k6, BG_R r1, BG_R r2_, BG_R r3_, BG_R r4)
{
    int i;
    for (i = 0; i < n; ++i) {
        double r2 = x1[i] - x[i];
        double r3 = h * f0[i] - r2;
        r1[i] = r2;
        r2_[i] = r3;
        r3_[i] = r2 - h * f1[i] - r3;
        r4[i] = h * (dd1 * f0[i] + dd3 * k3[i] + dd4 * k4[i] + dd5 * k5[i] + dd6 * k6[i] + dd7 * f1[i]);
    }
}

/* What quiet_step needs of a DOPRI5 step's dense output (n states), without the coefficients
   themselves (prepare_dense forms them when something reads the interpolant): per state the bound
   d of its distance from the chord, in dev its weight in quiet_step's test,
   (1 + BG_HERMITE_SLACK) d + BG_HERMITE_SLACK (|x| + |x1|) (the bound and the rounding room of
   its terms, one product per term of a guard), and the state xS at theta th, by the operations of
   dense_coeffs and interp (the same values). */
BG_WIDE BG_VEC static void dense_bound(int n, double h, BG_CR x, BG_CR x1, BG_CR f0, BG_CR f1, BG_CR k3, BG_CR k4,
                               BG_CR k5, BG_CR k6, BG_R dev, BG_R xS, double th)
{
    int i;
    double sv = 1.0 - th;
    for (i = 0; i < n; ++i) {
        double r2 = x1[i] - x[i];
        double r3 = h * f0[i] - r2;
        double r3v = r2 - h * f1[i] - r3;
        double r4v = h * (dd1 * f0[i] + dd3 * k3[i] + dd4 * k4[i] + dd5 * k5[i] + dd6 * k6[i] + dd7 * f1[i]);
        double d = 0.25 * fabs(r3) + (4.0 / 27.0) * fabs(r3v) + 0.0625 * fabs(r4v);
        dev[i] = (1.0 + BG_HERMITE_SLACK) * d + BG_HERMITE_SLACK * (fabs(x[i]) + fabs(x1[i]));
        xS[i] = x[i] + th * (r2 + sv * (r3 + th * (r3v + sv * r4v)));   /* the operations of interp */
    }
}

/* Dense output of the current step (w->t, w->h): state at t + theta h into out. */
static void prepare_dense(W *w)
{
    w->dense_ready = 1;
    if (w->o->method != BG_DOPRI5) return;
    dense_coeffs(w->nint, w->h, w->x, w->x1, w->f0, w->f1, w->k[2], w->k[3], w->k[4], w->k[5], w->rr[1], w->rr[2],
                 w->rr[3], w->rr[4]);
}

/* The cubic Hermite on theta in [0, 1] through (y0, m0) and (y1, m1), m the slope in theta
   (h dy/dt): p(theta) = b[0] y0 + b[1] m0 + b[2] y1 + b[3] m1 with the basis b from hermite3(),
   and p(theta) = c[0] + c[1] theta + c[2] theta^2 + c[3] theta^3 with the coefficients from
   hermite3_mono(). RK4's interpolant (interp), the guards' polynomials on an RK4 step
   (gpoly_prepare) and the linear outputs between step ends (lin_step) are this one cubic. */
static void hermite3(double th, double b[4])
{
    double t2 = th * th, t3 = t2 * th;
    b[0] = 2.0 * t3 - 3.0 * t2 + 1.0;
    b[1] = t3 - 2.0 * t2 + th;
    b[2] = 3.0 * t2 - 2.0 * t3;
    b[3] = t3 - t2;
}

static void hermite3_mono(double y0, double m0, double y1, double m1, double c[4])
{
    c[0] = y0;
    c[1] = m0;
    c[2] = -3.0 * y0 - 2.0 * m0 + 3.0 * y1 - m1;
    c[3] = 2.0 * y0 + m0 - 2.0 * y1 + m1;
}

/* A DOPRI5 dense output x + th (r1 + s (r2 + th (r3 + s r4))), s = 1 - th, over n states. */
BG_WIDE BG_VEC static void dense_eval(int n, double th, BG_R out, BG_CR x, BG_CR r1, BG_CR r2, BG_CR r3, BG_CR r4)
{
    int i;
    double s = 1.0 - th;
    for (i = 0; i < n; ++i) out[i] = x[i] + th * (r1[i] + s * (r2[i] + th * (r3[i] + s * r4[i])));
}

/* The monomial coefficients c[0..4] (c[0] = 0) in theta of the dense output's part
   th (R1 + s (R2 + th (R3 + s R4))), s = 1 - th, of one combination of the states (a guard's or
   an output's row applied to r1..r4). */
static void dense_mono(double R1, double R2, double R3, double R4, double c[5])
{
    c[0] = 0.0;
    c[1] = R1 + R2;
    c[2] = -R2 + R3 + R4;
    c[3] = -R3 - 2.0 * R4;
    c[4] = R4;
}

/* RK4's interpolant on a step of size h (s): the cubic Hermite through (x0, f0) and (x1, f1) at
   theta, over the first n states. */
BG_VEC static void hermite_states(int n, double th, double h, BG_R out, BG_CR x0, BG_CR f0, BG_CR x1, BG_CR f1)
{
    int i;
    double b[4], h00, h10, h01, h11;
    hermite3(th, b);
    h00 = b[0]; h10 = b[1]; h01 = b[2]; h11 = b[3];
    for (i = 0; i < n; ++i) out[i] = h00 * x0[i] + h10 * h * f0[i] + h01 * x1[i] + h11 * h * f1[i];
}

/* The current step's interpolant at theta, any theta from vtx_lo(w) (DOPRI5 without a kept
   previous step: its dense output continued back one step) up to vtx_hi; interp clamps theta to
   the step. */
static void interp_poly(W *w, double th, double *out)
{
    int n = w->nint;
    if (!w->dense_ready) prepare_dense(w);
    if (n < w->nx) memcpy(out + n, w->x + n, sizeof(double) * (size_t)(w->nx - n));
    if (w->o->method == BG_DOPRI5) dense_eval(n, th, out, w->x, w->rr[1], w->rr[2], w->rr[3], w->rr[4]);
    else hermite_states(n, th, w->h, out, w->x, w->f0, w->x1, w->f1);
}

/* The previous accepted step's interpolant (kept when prev_ok) at time t (s): DOPRI5's dense
   output, RK4's cubic Hermite through its ends (xprev, fprev) and (x, f0), the one interp_poly
   takes on a step; the states past nint at their current values. */
static void interp_prev(W *w, double t, double *out)
{
    int n = w->nint;
    double th = (t - w->t_prev) / w->h_prev;
    if (n < w->nx) memcpy(out + n, w->x + n, sizeof(double) * (size_t)(w->nx - n));
    if (w->o->method == BG_DOPRI5) dense_eval(n, th, out, w->xprev, w->rrp[1], w->rrp[2], w->rrp[3], w->rrp[4]);
    else hermite_states(n, th, w->h_prev, out, w->xprev, w->fprev, w->x, w->f0);
}

static void interp(W *w, double th, double *out)
{
    if (th <= 0.0) { memcpy(out, w->x, sizeof(double) * (size_t)w->nx); return; }
    if (th >= 1.0) { memcpy(out, w->x1, sizeof(double) * (size_t)w->nx); return; }
    interp_poly(w, th, out);
}

/* ---------------------------------------------------------------- outputs -------------- */

/* The vertex (time, value) of the parabola through (ta, ya), (tb, yb), (tc, yc), ta < tb < tc;
   0 when it has no vertex strictly between ta and tc. */
static int vertex3(double ta, double ya, double tb, double yb, double tc, double yc, double *tv, double *yv)
{
    double h0 = tb - ta, h1 = tc - tb, d1, d2, aa, bb, off;
    if (!(h0 > 0.0 && h1 > 0.0)) return 0;
    d1 = (yb - ya) / h0; d2 = (yc - yb) / h1; aa = (d2 - d1) / (h0 + h1);
    bb = (d1 * h1 + d2 * h0) / (h0 + h1);
    if (aa == 0.0) return 0;
    off = -bb / (2.0 * aa);
    if (!(off > -h0 && off < h1)) return 0;
    *tv = tb + off;
    *yv = yb - bb * bb / (4.0 * aa);
    return 1;
}

/* The earliest theta of the current step at which a vertex is evaluated: the previous step's
   start when that step is kept, else DOPRI5's dense output continued back one step (its fifth-order polynomial stays near the
   solution there: with n_scan 0 no previous step is kept, and taking the parabola instead read a
   friction force 5.8 kN past the run's, red team); RK4's cubic Hermite never (continued back it
   read a restrainer 0.78 kN above its yield force; RK4 keeps its previous step after the first). */
static double vtx_lo(const W *w)
{
    if (w->prev_ok && w->h > 0.0) return (w->t_prev - w->t) / w->h;    /* the previous step's start */
    return w->o->method == BG_DOPRI5 ? -1.0 : 0.0;
}

/* The state at time tv (theta th of the current step) on the interpolant that holds it (the
   previous step's when th < 0 and it is kept) into w->xi, and the input at tv. */
static void vtx_state(W *w, double tv, double th)
{
    if (th < 0.0 && w->prev_ok) interp_prev(w, tv, w->xi);
    else interp_poly(w, th, w->xi);
    input_at(w, tv);
}

/* 1 unless the state on the interpolant at a vertex's time te (s) leaves the current modes: an
   armed guard (positive at the step's start) below 0 there, an event the step-end checks did not
   see inside the step (RK4 beyond its accuracy, DOPRI5 with n_scan 0). A new extreme found on the
   interpolant is taken only where its modes hold (red team: a friction bearing's RK4 peak read
   148.73 kN for mu N = 147.15 on the cubic Hermite past a missed band -> slip). Where it
   evaluates, it leaves the input at t. */
static int vtx_holds(W *w, double te, double t)
{
    int k, ok = 1;
    double th;
    if (w->ng == 0 || !(w->h > 0.0)) return 1;
    th = (te - w->t) / w->h;
    if (!(th > vtx_lo(w) && th < w->vtx_hi)) return 1;      /* no interpolant there (a bounded parabola's vertex) */
    vtx_state(w, te, th);
    if (eval_g(w, te, w->xi, w->gi) == 0)
        for (k = 0; k < w->ng; ++k)
            if (w->armed[k] && w->gi[k] < 0.0) { ok = 0; break; }
    input_at(w, t);
    return ok;
}

/* Output i at time tv (theta th of the current step) on the interpolant that holds it (the
   previous step's when th < 0 and it is kept), into *y: 1, or 0 when not finite. Leaves the input
   at tv (the caller restores it). */
static int vtx_output(W *w, int i, double tv, double th, double *y)
{
    vtx_state(w, tv, th);
    if (eval_y_nl(w, tv, w->xi, w->yv) != 0 || !isfinite(w->yv[i])) return 0;
    *y = w->yv[i];
    return 1;
}

/* The extremum of output i between three samples whose middle one (tb, yb) is a local extremum,
   into (*te, *ye) (the caller passes the middle sample). Where the samples are of the current
   step's scan (peaks_dense), successive parabolic interpolation on the output evaluated on the
   step's interpolant (continued back at most one step): the peak is a value the solution takes,
   so a kink between the samples (a friction force reversing, a contact closing), where three
   samples hold no parabola, cannot lift it above every value the run reached (the parabola's
   vertex did: 2139 kN for a force bounded by mu N = 1797 kN at RK4 dt 1e-3, red team); a smooth
   extremum converges in two to four evaluations. Where no interpolant holds the vertex (it lies
   more than one current step back, after the step shrank), the parabola's vertex when it rises
   above the middle sample by no more than the samples differ times the ratio of their spacings
   (a bounded extrapolation, the one value reported that the solution need not take). */
static void vertex_value(W *w, int i, double t, double ta, double ya, double tb, double yb, double tc, double yc,
                         double *te, double *ye)
{
    double tv, yv, yp, s = yb >= ya ? 1.0 : -1.0, th, lo;
    int it, moved = 0;
    /* the thetas the interpolants hold: the previous step's when kept, else DOPRI5's current one
       continued back one step (n_scan 0 keeps none), RK4's from its start; forward up to vtx_hi */
    lo = vtx_lo(w);
    for (it = 0; it < 4 && vertex3(ta, ya, tb, yb, tc, yc, &tv, &yp); ++it) {
        th = w->h > 0.0 ? (tv - w->t) / w->h : 2.0;
        if (it == 0 && !(w->vtx_ok && th > lo && th < w->vtx_hi)) {
            /* no interpolant holds the vertex: the parabola's, when it rises above the middle sample
               by no more than the samples differ, scaled by the ratio of their spacings */
            double r = fmax((tb - ta) / (tc - tb), (tc - tb) / (tb - ta));
            if (fabs(yp - yb) <= fmax(fabs(yb - ya), fabs(yc - yb)) * r) { tb = tv; yb = yp; }
            break;
        }
        if (!(th > lo && th < w->vtx_hi) || fabs(tv - tb) <= 1e-9 * (tc - ta)) break;
        moved = 1;
        if (!vtx_output(w, i, tv, th, &yv)) break;
        if (s * (yv - yb) > 0.0) {          /* a better extremum: the bracket closes on it */
            if (tv < tb) { tc = tb; yc = yb; } else { ta = tb; ya = yb; }
            tb = tv; yb = yv;
        } else if (tv < tb) {
            ta = tv; ya = yv;
        } else {
            tc = tv; yc = yv;
        }
    }
    if (moved) input_at(w, t);
    *te = tb; *ye = yb;
}

/* An extremum of output i inside the first or the last sample interval of a mode segment, which
   the middle-sample test cannot see: the samples fall away from that end, and the extremum lies
   between the end and its neighbour (red team: a contact force's maximum 0.17 ms before a
   bearing's event, 11392.885 kN reported at the event for 11393.175 on the run, 2.5e-5 low at
   rtol 1e-8; a backfill's damping force just after its switch, 2444.15 for 2444.33). With the
   samples (ta, ya) < (tb, yb) < (tc, yc): the parabola through them, its vertex inside the end
   interval (ta, tb) (first) or (tb, tc) (last) and beyond both of its ends, is evaluated on the
   interpolant and, when the output is there too, refined by vertex_value. */
static void peak_edge(W *w, int i, double t, double ta, double ya, double tb, double yb, double tc, double yc,
                      int last)
{
    bg_result *r = w->r;
    double tv, yp, yv, te, ye, th, lo, t0 = last ? tb : ta, t1 = last ? tc : tb, y0 = last ? yb : ya;
    double y1 = last ? yc : yb, sg;
    if (!vertex3(ta, ya, tb, yb, tc, yc, &tv, &yp) || !(tv > t0 && tv < t1) || !(w->h > 0.0)) return;
    sg = yp > y0 && yp > y1 ? 1.0 : (yp < y0 && yp < y1 ? -1.0 : 0.0);
    if (sg == 0.0) return;
    th = (tv - w->t) / w->h;
    lo = vtx_lo(w);
    if (!(w->vtx_ok && th > lo && th < w->vtx_hi)) return;
    if (vtx_output(w, i, tv, th, &yv) && sg * (yv - y0) > 0.0 && sg * (yv - y1) > 0.0) {
        vertex_value(w, i, t, t0, y0, tv, yv, t1, y1, &te, &ye);
        if (!((ye > r->peak_max[i] || ye < r->peak_min[i]) && !vtx_holds(w, te, t))) {
            if (ye > r->peak_max[i]) { r->peak_max[i] = ye; r->t_max[i] = te; }
            if (ye < r->peak_min[i]) { r->peak_min[i] = ye; r->t_min[i] = te; }
        }
    }
    input_at(w, t);
}

/* One output sample (t, y) in time order: running max/min, and where the previous sample is a
   local extremum of an output, the extremum between the samples (vertex_value). The
   three-sample history is cleared at events (outputs may jump with the mode). */
static void peak_point(W *w, double t, const double *y)
{
    int j;
    bg_result *r = w->r;
    for (j = 0; j < w->nnl; ++j) {
        int i = w->pk_nl[j];
        double v = y[i];
        if (v > r->peak_max[i]) { r->peak_max[i] = v; r->t_max[i] = t; }
        if (v < r->peak_min[i]) { r->peak_min[i] = v; r->t_min[i] = t; }
        if (w->nhist >= 2) {
            double y0 = w->ypp[i], y1 = w->yprev[i];
            if ((y1 > y0 && y1 >= v) || (y1 < y0 && y1 <= v)) {
                double te = w->tp, ye = y1;
                vertex_value(w, i, t, w->tpp, y0, w->tp, y1, t, v, &te, &ye);
                if ((ye > r->peak_max[i] || ye < r->peak_min[i]) && te != w->tp && w->vtx_ok && !vtx_holds(w, te, t)) {
                    te = w->tp; ye = y1;           /* the modes do not hold there: the sample */
                }
                if (ye > r->peak_max[i]) { r->peak_max[i] = ye; r->t_max[i] = te; }
                if (ye < r->peak_min[i]) { r->peak_min[i] = ye; r->t_min[i] = te; }
            } else {
                /* the ends of a mode segment: its first interval (the third sample since the
                   restart) and, at an event, its last */
                if (w->nhist == 2) peak_edge(w, i, t, w->tpp, y0, w->tp, y1, t, v, 0);
                if (w->seg_end) peak_edge(w, i, t, w->tpp, y0, w->tp, y1, t, v, 1);
            }
        }
    }
    if (y == w->y) {   /* the history by rotating the three buffers (w->y is scratch elsewhere) */
        double *o = w->ypp;
        w->ypp = w->yprev; w->yprev = w->y; w->y = o;
    } else {
        memcpy(w->ypp, w->yprev, sizeof(double) * (size_t)w->ny);
        memcpy(w->yprev, y, sizeof(double) * (size_t)w->ny);
    }
    w->tpp = w->tp;
    w->tp = t;
    w->nhist++;
}

/* The code of an outputs call at (t, x) that returned rc != 0 with y: < 0 fatal; > 0 an output
   not finite, reported as BG_ERR_NONFINITE naming the first such output by its index. */
static int out_fail(W *w, int rc, double t, const double *x, const double *y)
{
    char msg[96];
    int i = 0;
    if (rc < 0) return fail(w, BG_ERR_RHS, "outputs", t, x, "outputs function failed");
    while (i < w->ny && isfinite(y[i])) ++i;
    snprintf(msg, sizeof msg, "non-finite output %d at t = %.17g s", i < w->ny ? i : -1, t);
    return fail(w, BG_ERR_NONFINITE, "outputs", t, x, msg);
}

static int peaks_at(W *w, double t, const double *x)
{
    int rc;
    if (w->nnl == 0) return 0;
    input_at(w, t);
    rc = eval_y_nl(w, t, x, w->y);
    if (rc != 0) return out_fail(w, rc, t, x, w->y);
    peak_point(w, t, w->y);
    return 0;
}

/* Peaks over the current step up to theta_end: its interior scan points and, when theta_end
   is 1, its end, from the dense output. */
static int peaks_dense(W *w, double th_end)
{
    int npts = w->nscan + 1, j, rc = 0;
    if (w->nnl == 0) return 0;
    w->vtx_ok = 1;
    w->vtx_hi = 1.0;
    for (j = 1; j <= npts; ++j) {
        double th = (double)j / (double)npts;
        if (th > th_end) break;
        if (j < npts) {
            if (halted(w, 1)) { rc = stop_run(w); break; }
            interp(w, th, w->xi);
            rc = peaks_at(w, w->t + th * w->h, w->xi);
        } else {
            rc = peaks_at(w, w->t + w->h, w->x1);
        }
        if (rc) break;
    }
    w->vtx_ok = 0;
    return rc;
}

/* Linear outputs y = c0 + C x and their rates C xdot, one per distinct row of C (lin_rows). */
/* lin_eval's sums term by term over the rows (lin_order's layout): each row's terms in the order of
   its states, so the same sums bit for bit as row by row. Element-wise: lin_terms_wide, the same
   loops vectorised (the states gathered), where the rows are many (BG_LIN_WIDE_ROWS); with a few
   rows the gathers cost more than they save (issue 26, bench_lean: RK4 with the 7 requested
   outputs 283-287 ms plain, 292-296 ms vectorised; the default DOPRI5 run, 60 rows, 18.6 -> 18.3 ms
   vectorised; lin_eval row by row was 9.5 % of that run's instructions, 32 a row) */
#define BG_LIN_TERMS_BODY                                         \
    int j, k;                                                     \
    for (j = 0; j < n; ++j) {                                     \
        y[j] = c0[j];                                             \
        yd[j] = 0.0;                                              \
    }                                                             \
    for (k = 0; k < kmax; ++k) {                                  \
        const int *restrict ck = col + (size_t)k * (size_t)n;     \
        BG_CR vk = c + (size_t)k * (size_t)n;                     \
        int m = nk[k];                                            \
        for (j = 0; j < m; ++j) {                                 \
            double a = vk[j];                                     \
            int i = ck[j];                                        \
            y[j] += a * x[i];                                     \
            yd[j] += a * xdot[i];                                 \
        }                                                         \
    }
#define BG_LIN_WIDE_ROWS 16

static void lin_terms(int n, int kmax, const int *nk, const int *restrict col, BG_CR c, BG_CR c0, BG_CR x,
                      BG_CR xdot, BG_R y, BG_R yd)
{
    BG_LIN_TERMS_BODY
}

BG_WIDE BG_VEC static void lin_terms_wide(int n, int kmax, const int *nk, const int *restrict col, BG_CR c, BG_CR c0,
                                          BG_CR x, BG_CR xdot, BG_R y, BG_R yd)
{
    BG_LIN_TERMS_BODY
}

static void lin_eval(const W *w, const double *x, const double *xdot, double *y, double *yd)
{
    int k;
    (w->nlu >= BG_LIN_WIDE_ROWS ? lin_terms_wide : lin_terms)(w->nlu, w->ell_k, w->ell_n, w->ell_col, w->ell_c,
                                                            w->lin_c0, x, xdot, y, yd);
    /* support displacements u[2 nsup + s] (w->u set by the caller); their rates are the support
       velocities u[nsup + s] (rows with such terms are never merged: row = output slot) */
    for (k = 0; k < w->nluz; ++k) {
        y[w->lin_uidx[k]] += w->lin_uc[k] * w->u[2 * w->nsup + w->lin_usup[k]];
        yd[w->lin_uidx[k]] += w->lin_uc[k] * w->u[w->nsup + w->lin_usup[k]];
    }
}

/* The running extremes of a distinct linear row j (w->lpk: max, min and their times, 4 nlu);
   copied to the outputs of the row by lin_flush. */
static void lin_peak(W *w, int j, double t, double v)
{
    double *pk = w->lpk + j;
    int n = w->nlu;
    if (v > pk[0]) { pk[0] = v; pk[2 * n] = t; }
    if (v < pk[n]) { pk[n] = v; pk[3 * n] = t; }
}

/* The peaks of the linear outputs into the result (at the end of a run, whatever its end). */
static void lin_flush(W *w)
{
    int j;
    bg_result *r = w->r;
    for (j = 0; j < w->nlin && w->lpk; ++j) {
        const double *pk = w->lpk + w->lin_urow[j];
        int i = w->pk_lin[j], n = w->nlu;
        r->peak_max[i] = pk[0]; r->peak_min[i] = pk[n]; r->t_max[i] = pk[2 * n]; r->t_min[i] = pk[3 * n];
    }
}

/* DOPRI5: linear row j at its extremum on the step's dense output, a quartic in the step's theta
   (plus, for a row with support displacements, those of the ground at their velocities and
   accelerations), near the Hermite's extremum at theta *s of the part [t, t + h] of the step
   (h <= w->h: an event's part): Newton on the derivative from there, kept inside the part.
   Returns the value and moves *s there; NAN when it does not converge inside. The Hermite on
   (y, dy/dt) is a cubic: at rtol 1e-6 its extremum of a damping force read 8.6e-5 below the
   run's own history (red team); the dense output is the run's. Leaves the input at t + h. */
static double lin_dense_extremum(W *w, int j, double h, double *s)
{
    int q, it, n = w->nint, sup = 0, ok = 0;
    double R1 = 0.0, R2 = 0.0, R3 = 0.0, R4 = 0.0, c[5], c1, c2, c3, c4, sc = h / w->h, th = *s * sc, y0 = w->ly[j];
    double hh = w->h, dg0 = 0.0, dg = 0.0;
    for (q = 0; q < w->nluz; ++q) sup |= w->lin_uidx[q] == j;
    if (!w->dense_ready) prepare_dense(w);
    for (q = w->lin_ptr[j]; q < w->lin_ptr[j + 1]; ++q) {
        int i = w->lin_col[q];
        double c = w->lin_c[q];
        if (i >= n) continue;                  /* a state not integrated: constant */
        R1 += c * w->rr[1][i]; R2 += c * w->rr[2][i]; R3 += c * w->rr[3][i]; R4 += c * w->rr[4][i];
    }
    dense_mono(R1, R2, R3, R4, c);
    c1 = c[1]; c2 = c[2]; c3 = c[3]; c4 = c[4];
    if (sup) {                                 /* the support displacements at the step start */
        input_at(w, w->t);
        for (q = 0; q < w->nluz; ++q)
            if (w->lin_uidx[q] == j) dg0 += w->lin_uc[q] * w->u[2 * w->nsup + w->lin_usup[q]];
    }
    for (it = 0; it < 6; ++it) {
        double d1 = c1 + th * (2.0 * c2 + th * (3.0 * c3 + th * 4.0 * c4));
        double d2 = 2.0 * c2 + th * (6.0 * c3 + th * 12.0 * c4), step;
        if (sup) {
            input_at(w, w->t + th * hh);
            for (q = 0; q < w->nluz; ++q) {
                if (w->lin_uidx[q] != j) continue;
                d1 += hh * w->lin_uc[q] * w->u[w->nsup + w->lin_usup[q]];
                d2 += hh * hh * w->lin_uc[q] * w->u[w->lin_usup[q]];
            }
        }
        if (!(d2 != 0.0)) break;
        step = d1 / d2;
        th -= step;
        if (!(th > 0.0 && th < sc)) break;
        if (fabs(step) <= 1e-13) { ok = 1; break; }
    }
    if (ok && sup) {
        input_at(w, w->t + th * hh);
        for (q = 0; q < w->nluz; ++q)
            if (w->lin_uidx[q] == j) dg += w->lin_uc[q] * w->u[2 * w->nsup + w->lin_usup[q]];
    }
    if (sup) input_at(w, w->t + h);
    if (!ok) return NAN;
    *s = th / sc;
    return y0 + th * (c1 + th * (c2 + th * (c3 + th * c4))) + (dg - dg0);
}

/* The extremes of one linear row j inside a step [t, t + h] (the cubic Hermite through (y0, m0)
   and (y1, m1), m = h dy/dt): its derivative a theta^2 + b theta + c changes sign inside (0, 1)
   only if it differs in sign at the ends, or the vertex of the parabola lies inside with the
   other sign; the roots in closed form. */
static void lin_inside(W *w, int j, double t, double h, double y0, double m0, double y1, double m1)
{
    double a = 6.0 * (y0 - y1) + 3.0 * (m0 + m1), b = 6.0 * (y1 - y0) - 4.0 * m0 - 2.0 * m1, c = m0;
    double th[2], e1v = a + b + c;
    int nr = 0, q;
    if (c * e1v > 0.0) {
        double v;
        if (a == 0.0) return;
        v = -b / (2.0 * a);
        if (!(v > 0.0 && v < 1.0) || !(c * (c - b * b / (4.0 * a)) < 0.0)) return;
    }
    if (a == 0.0) {
        if (b != 0.0) th[nr++] = -c / b;
    } else {
        double disc = b * b - 4.0 * a * c;
        if (disc >= 0.0) {
            /* the numerically stable pair of roots */
            double sq = sqrt(disc), qq = -0.5 * (b + (b >= 0.0 ? sq : -sq));
            if (qq != 0.0) { th[nr++] = qq / a; th[nr++] = c / qq; }
            else th[nr++] = 0.0;
        }
    }
    for (q = 0; q < nr; ++q) {
        double s = th[q], bs[4], v, pk0 = w->lpk[j], pk1 = w->lpk[w->nlu + j];
        if (!(s > 0.0 && s < 1.0)) continue;
        hermite3(s, bs);
        v = bs[0] * y0 + bs[1] * m0 + bs[2] * y1 + bs[3] * m1;
        if (w->o->method == BG_DOPRI5 && (v > pk0 || v < pk1)) {
            /* a new extreme: taken on the dense output, the run's own solution */
            double sd = s, vd = lin_dense_extremum(w, j, h, &sd);
            if (vd == vd) { s = sd; v = vd; }
        }
        lin_peak(w, j, t + s * h, v);
    }
}

/* 1 when the cubic Hermite on a step through (a, m0) and (b, m1) (m = h dy/dt; a and b within
   [pmin, pmax]) may leave [pmin, pmax] inside the step: not when the inner Bezier points
   a + m0/3 and b - m1/3 lie inside with room for the rounding of its evaluation (the cubic lies in
   the hull of its Bezier points, and a, b are inside already), nor when it is monotone (the
   Bernstein coefficients m0, 3 (b - a) - m0 - m1, m1 of its derivative of one sign: an energy
   quadrature, a constant row), its extremes then its ends. Skipping the roots then changes no
   peak. The hull first, no other test: most rows of most steps end there (issue 26, the lean
   baseline's order; a test of the end values widened by 0.15 (|m0| + |m1|) before it cost more
   than the few rows it passed and the hull does not: the default DOPRI5 run 214 -> 212 M
   instructions, RK4 780 -> 765 M, the same peaks). */
BG_INLINE int lin_hull(double a, double b, double m0, double m1, double pmax, double pmin)
{
    double p1 = a + m0 * (1.0 / 3.0), p2 = b - m1 * (1.0 / 3.0), qm = 3.0 * (b - a) - m0 - m1;
    double sl = BG_HERMITE_SLACK * (fabs(a) + fabs(b) + fabs(m0) + fabs(m1));
    int inside = (p1 + sl < pmax) & (p2 + sl < pmax) & (p1 - sl > pmin) & (p2 - sl > pmin);
    int mono = ((m0 >= 0.0) & (qm >= 0.0) & (m1 >= 0.0)) | ((m0 <= 0.0) & (qm <= 0.0) & (m1 <= 0.0));
    return !inside & !mono;              /* without a branch: lin_ends vectorises it */
}

/* The linear outputs at a (re)start (t, x, xdot): the start of the next step's Hermite. */
static void lin_restart(W *w, double t, const double *x, const double *xdot)
{
    int j;
    if (w->nlin == 0) return;
    if (w->nluz > 0) input_at(w, t);
    lin_eval(w, x, xdot, w->ly, w->lyd);
    for (j = 0; j < w->nlu; ++j) lin_peak(w, j, t, w->ly[j]);
}

/* The step ends y1 (rates d1; starts y0, d0) of the n distinct linear rows into their running
   extremes (end time te), and per row lin_hull's answer (flag: 1 when its cubic may leave them);
   returns 1 when any row has one. Element-wise and without a branch, so that it vectorises: the
   same values and answers bit for bit as row by row (issue 26: lin_step's row loop was 17 % of
   the default run's instructions, 63 a row). */
BG_WIDE BG_VEC static long lin_ends(int n, double h, double te, BG_CR y0, BG_CR y1, BG_CR d0, BG_CR d1, BG_R pmax,
                                    BG_R pmin, BG_R tmax, BG_R tmin, long *restrict flag)
{
    int j;
    long any = 0;
    for (j = 0; j < n; ++j) {
        double a = y0[j], b = y1[j], m0 = h * d0[j], m1 = h * d1[j], hi = pmax[j], lo = pmin[j];
        long up = b > hi, dn = b < lo, f;
        hi = up ? b : hi;
        lo = dn ? b : lo;
        pmax[j] = hi;
        pmin[j] = lo;
        tmax[j] = up ? te : tmax[j];
        tmin[j] = dn ? te : tmin[j];
        f = lin_hull(a, b, m0, m1, hi, lo);
        flag[j] = f;
        any |= f;
    }
    return any;
}

/* Extrema of the linear outputs over [t, t + h]: the cubic Hermite on (y, dy/dt) at both ends
   (the step-end values at (x1, f1)), per distinct row. A row whose cubic cannot leave its running
   extremes is not solved (lin_hull, all rows at once in lin_ends; the rows solve their cubics
   one by one after it, each row's extremes its own). After the first seconds most rows of most
   steps end there, for RK4 as for DOPRI5 (a skip of the rows whose drift bound stayed inside their
   extremes, RK4's until 2026-12-21, cost more than these vector loops: the every-output RK4 run
   2191 -> 1375 M instructions without it, 7 outputs 757 -> 727 M). */
static void lin_step(W *w, double t, double h, const double *x1, const double *f1)
{
    int j, n = w->nlu;
    if (w->nlin == 0) return;
    if (w->nluz > 0) input_at(w, t + h);
    lin_eval(w, x1, f1, w->ly1, w->lyd1);
    if (lin_ends(n, h, t + h, w->ly, w->ly1, w->lyd, w->lyd1, w->lpk, w->lpk + n, w->lpk + 2 * n, w->lpk + 3 * n,
                 w->lin_flag))
        for (j = 0; j < n; ++j)
            if (w->lin_flag[j]) lin_inside(w, j, t, h, w->ly[j], h * w->lyd[j], w->ly1[j], h * w->lyd1[j]);
    { double *sw = w->ly; w->ly = w->ly1; w->ly1 = sw; sw = w->lyd; w->lyd = w->lyd1; w->lyd1 = sw; }
}

/* 1 when the linear rows j and k (CSR rows, offsets) are the same bit for bit */
static int lin_same_row(const W *w, const int *ptr, const int *col, const double *c, int j, int k)
{
    int q, n = ptr[j + 1] - ptr[j];
    if (n != ptr[k + 1] - ptr[k] || memcmp(&w->lin_c0[j], &w->lin_c0[k], sizeof(double)) != 0) return 0;
    for (q = 0; q < n; ++q)
        if (col[ptr[j] + q] != col[ptr[k] + q] || memcmp(&c[ptr[j] + q], &c[ptr[k] + q], sizeof(double)) != 0)
            return 0;
    return 1;
}

/* The coefficients of the linear outputs (read state by state, lin_idx the output slot) as rows,
   each in the order of the states (a stable counting sort by output, so that lin_eval adds each
   output's terms in the order they were read), and equal rows merged (unit.A1 and u_S1 are one
   state): w->nlu distinct rows, w->lin_urow the row of each output slot. Without merging when any
   output has support-displacement terms. Returns 0, or -1 out of memory. */
/* The distinct rows renumbered by their number of terms, most first (stable: rows of as many terms
   keep their order), and lin_terms' layout of them: for each k, term k of the first ell_n[k] rows
   (those with more than k terms) by column. A row's number is internal (lin_urow maps each output
   to it, lin_uidx the support terms): the peaks and their times are those of any order, bit for
   bit. Padded with empty rows to a multiple of BG_LIN_LANES (w->nlu counts them): the vector loops
   of lin_terms and lin_ends then end without a scalar remainder (7 rows cost 47 instructions a row
   and step in lin_ends, the three of the remainder most of them). 0, or -1 out of memory. */
static int lin_order(W *w)
{
    int n0 = w->nlu, n = (w->nlu + BG_LIN_LANES - 1) / BG_LIN_LANES * BG_LIN_LANES, j, k, q, kmax = 0, *cnt, *perm, *inv;
    int *ptr, *col;
    double *c, *c0;
    /* the empty rows of the padding: no terms, offset 0 (never an output's: lin_urow; lin_hull never
       flags them, their cubic is the constant 0) */
    for (j = n0; j < n; ++j) {
        w->lin_ptr[j + 1] = w->lin_ptr[j];
        w->lin_c0[j] = 0.0;
    }
    for (j = 0; j < n; ++j) kmax = w->lin_ptr[j + 1] - w->lin_ptr[j] > kmax ? w->lin_ptr[j + 1] - w->lin_ptr[j] : kmax;
    cnt = zalloc((size_t)kmax + 2, sizeof(int));
    perm = zalloc((size_t)n, sizeof(int));
    inv = zalloc((size_t)n, sizeof(int));
    ptr = zalloc((size_t)n + 1, sizeof(int));
    col = zalloc((size_t)w->lin_ptr[n], sizeof(int));
    c = zalloc((size_t)w->lin_ptr[n], sizeof(double));
    c0 = zalloc((size_t)n, sizeof(double));
    w->ell_n = zalloc((size_t)kmax, sizeof(int));
    w->ell_col = zalloc((size_t)kmax * (size_t)n, sizeof(int));
    w->ell_c = zalloc((size_t)kmax * (size_t)n, sizeof(double));
    if (!cnt || !perm || !inv || !ptr || !col || !c || !c0 || !w->ell_n || !w->ell_col || !w->ell_c) {
        free(cnt); free(perm); free(inv); free(ptr); free(col); free(c); free(c0);
        return -1;
    }
    /* a counting sort by the number of terms, descending */
    for (j = 0; j < n; ++j) cnt[kmax - (w->lin_ptr[j + 1] - w->lin_ptr[j]) + 1]++;
    for (k = 0; k <= kmax; ++k) cnt[k + 1] += cnt[k];
    for (j = 0; j < n; ++j) {
        int at = cnt[kmax - (w->lin_ptr[j + 1] - w->lin_ptr[j])]++;
        perm[at] = j;
        inv[j] = at;
    }
    for (j = 0; j < n; ++j) {
        int o = perm[j], m = w->lin_ptr[o + 1] - w->lin_ptr[o];
        ptr[j + 1] = ptr[j] + m;
        for (q = 0; q < m; ++q) {
            col[ptr[j] + q] = w->lin_col[w->lin_ptr[o] + q];
            c[ptr[j] + q] = w->lin_c[w->lin_ptr[o] + q];
            w->ell_col[(size_t)q * (size_t)n + (size_t)j] = col[ptr[j] + q];
            w->ell_c[(size_t)q * (size_t)n + (size_t)j] = c[ptr[j] + q];
            w->ell_n[q] = j + 1;
        }
        c0[j] = w->lin_c0[o];
    }
    memcpy(w->lin_ptr, ptr, sizeof(int) * ((size_t)n + 1));
    memcpy(w->lin_col, col, sizeof(int) * (size_t)ptr[n]);
    memcpy(w->lin_c, c, sizeof(double) * (size_t)ptr[n]);
    memcpy(w->lin_c0, c0, sizeof(double) * (size_t)n);
    for (j = 0; j < w->nlin; ++j) w->lin_urow[j] = inv[w->lin_urow[j]];
    for (k = 0; k < w->nluz; ++k) w->lin_uidx[k] = inv[w->lin_uidx[k]];
    w->ell_k = kmax;
    w->nlu = n;
    free(cnt); free(perm); free(inv); free(ptr); free(col); free(c); free(c0);
    return 0;
}

static int lin_rows(W *w)
{
    int j, k, nz = w->nlz, nl = w->nlin, *col, *pos, *ptr;
    double *c, *c0u;
    c0u = zalloc((size_t)nl, sizeof(double));
    ptr = zalloc((size_t)nl + 1, sizeof(int));
    col = zalloc((size_t)nz, sizeof(int));
    c = zalloc((size_t)nz, sizeof(double));
    pos = zalloc((size_t)nl + 1, sizeof(int));
    w->lin_urow = zalloc((size_t)nl, sizeof(int));
    w->lin_ptr = zalloc((size_t)nl + 1 + BG_LIN_LANES, sizeof(int));
    w->lpk = zalloc(4 * ((size_t)nl + BG_LIN_LANES), sizeof(double));
    w->lin_flag = zalloc((size_t)nl + BG_LIN_LANES, sizeof(long));
    if (!c0u || !ptr || !col || !c || !pos || !w->lin_urow || !w->lin_ptr || !w->lpk || !w->lin_flag) {
        free(c0u); free(ptr); free(col); free(c); free(pos);
        return -1;
    }
    for (k = 0; k < nz; ++k) ptr[w->lin_idx[k] + 1]++;
    for (j = 0; j < nl; ++j) ptr[j + 1] += ptr[j];
    memcpy(pos, ptr, sizeof(int) * (size_t)nl);
    for (k = 0; k < nz; ++k) {
        int q = pos[w->lin_idx[k]]++;
        col[q] = w->lin_col[k];
        c[q] = w->lin_c[k];
    }
    /* merge: the distinct rows in order of first use, compacted in place into lin_col, lin_c, lin_c0 */
    w->nlu = 0;
    for (j = 0; j < nl; ++j) {
        int u = -1, q, n = ptr[j + 1] - ptr[j];
        for (k = 0; k < j && w->nluz == 0 && u < 0; ++k)
            if (pos[k] >= 0 && lin_same_row(w, ptr, col, c, j, k)) u = pos[k];
        if (u >= 0) { w->lin_urow[j] = u; pos[j] = -1; continue; }
        u = w->nlu++;
        w->lin_urow[j] = pos[j] = u;       /* pos[j] >= 0: j is the first row of its kind */
        w->lin_ptr[u + 1] = w->lin_ptr[u] + n;
        for (q = 0; q < n; ++q) {
            w->lin_col[w->lin_ptr[u] + q] = col[ptr[j] + q];
            w->lin_c[w->lin_ptr[u] + q] = c[ptr[j] + q];
        }
        c0u[u] = w->lin_c0[j];
    }
    memcpy(w->lin_c0, c0u, sizeof(double) * (size_t)w->nlu);
    free(c0u); free(ptr); free(col); free(c); free(pos);
    if (lin_order(w) != 0) return -1;
    for (j = 0; j < w->nlu; ++j) {
        double *pk = w->lpk + j;
        pk[0] = -HUGE_VAL; pk[w->nlu] = HUGE_VAL; pk[2 * w->nlu] = pk[3 * w->nlu] = w->t;
    }
    return 0;
}

/* Split the tracked outputs into linear and other ones and read the coefficients of the linear
   ones: y(0) and y(e_i) - y(0) with the modes and input of the start (exact for an affine y). */
static int peaks_setup(W *w)
{
    const bg_model *m = w->m;
    bg_result *r = w->r;
    int i, j, ny = w->ny, nx = w->nx, nsel = r->peak_sel ? r->npeak : ny, nz = 0, cap = 0;
    double *y0, *xp;
    for (i = 0; i < ny; ++i) {
        r->peak_max[i] = r->peak_min[i] = r->t_max[i] = r->t_min[i] = r->peak_sel ? NAN : 0.0;
    }
    for (j = 0; j < nsel; ++j) {
        int k = r->peak_sel ? r->peak_sel[j] : j;
        if (k < 0 || k >= ny) return fail(w, BG_ERR_ARGS, "bg_integrate", w->t, w->x, "peak_sel: output index out of range");
        if (r->peak_max[k] == -HUGE_VAL) continue;     /* listed twice */
        r->peak_max[k] = -HUGE_VAL; r->peak_min[k] = HUGE_VAL; r->t_max[k] = r->t_min[k] = w->t;
        if (m->y_linear && (m->y_linear[k] == 1 || (m->y_linear[k] == 2 && m->multi))) w->pk_lin[w->nlin++] = k;
        else w->pk_nl[w->nnl++] = k;
    }
    /* the outputs of the model's outputs_nl_ws are those with y_linear 0: used when they hold pk_nl,
       and, the model having memo variants (outputs_ws), with their workspace only (nws > 0) */
    w->outputs_nl_ws = m->y_linear && (m->nws > 0 || !m->outputs_ws) ? m->outputs_nl_ws : NULL;
    for (j = 0; j < w->nnl && w->outputs_nl_ws; ++j) if (m->y_linear[w->pk_nl[j]] != 0) w->outputs_nl_ws = NULL;
    if (w->nlin == 0) return 0;
    y0 = w->yprev; xp = w->tmp;
    memset(xp, 0, sizeof(double) * (size_t)nx);
    /* probed at u = 0: the support displacements of flag-2 outputs are read below */
    memset(w->u, 0, sizeof(double) * (size_t)(m->nu > 3 * m->nsup ? m->nu : 3 * m->nsup));
    w->seg_lo = w->seg_hi = 0.0;
    if (eval_y(w, w->t, xp, y0) < 0) return fail(w, BG_ERR_RHS, "outputs", w->t, xp, "outputs function failed");
    for (j = 0; j < w->nlin; ++j) w->lin_c0[j] = y0[w->pk_lin[j]];
    for (i = 0; i < nx; ++i) {
        xp[i] = 1.0;
        if (eval_y(w, w->t, xp, w->y) < 0) return fail(w, BG_ERR_RHS, "outputs", w->t, xp, "outputs function failed");
        xp[i] = 0.0;
        for (j = 0; j < w->nlin; ++j) {
            double cij = w->y[w->pk_lin[j]] - w->lin_c0[j];
            if (cij == 0.0) continue;
            if (nz == cap) {
                int *ni, *nj;
                double *nc;
                cap = cap ? 2 * cap : 64;
                ni = realloc(w->lin_idx, sizeof(int) * (size_t)cap);
                if (ni) w->lin_idx = ni;
                nj = realloc(w->lin_col, sizeof(int) * (size_t)cap);
                if (nj) w->lin_col = nj;
                nc = realloc(w->lin_c, sizeof(double) * (size_t)cap);
                if (nc) w->lin_c = nc;
                if (!ni || !nj || !nc) return fail(w, BG_ERR_ALLOC, "bg_integrate", w->t, NULL, "out of memory");
            }
            w->lin_idx[nz] = j;
            w->lin_col[nz] = i;
            w->lin_c[nz] = cij;
            nz++;
        }
    }
    w->nlz = nz;
    if (m->multi) {
        int s, cu = 0;
        for (s = 0; s < w->nsup; ++s) {
            w->u[2 * w->nsup + s] = 1.0;
            if (eval_y(w, w->t, xp, w->y) < 0) return fail(w, BG_ERR_RHS, "outputs", w->t, xp, "outputs function failed");
            w->u[2 * w->nsup + s] = 0.0;
            for (j = 0; j < w->nlin; ++j) {
                double cij = w->y[w->pk_lin[j]] - w->lin_c0[j];
                if (cij == 0.0) continue;
                if (w->nluz == cu) {
                    int *ni, *nj;
                    double *nc;
                    cu = cu ? 2 * cu : 16;
                    ni = realloc(w->lin_uidx, sizeof(int) * (size_t)cu);
                    if (ni) w->lin_uidx = ni;
                    nj = realloc(w->lin_usup, sizeof(int) * (size_t)cu);
                    if (nj) w->lin_usup = nj;
                    nc = realloc(w->lin_uc, sizeof(double) * (size_t)cu);
                    if (nc) w->lin_uc = nc;
                    if (!ni || !nj || !nc) return fail(w, BG_ERR_ALLOC, "bg_integrate", w->t, NULL, "out of memory");
                }
                w->lin_uidx[w->nluz] = j;
                w->lin_usup[w->nluz] = s;
                w->lin_uc[w->nluz] = cij;
                w->nluz++;
            }
        }
    }
    if (lin_rows(w) != 0) return fail(w, BG_ERR_ALLOC, "bg_integrate", w->t, NULL, "out of memory");
    return 0;
}

/* Sampled outputs at t0 + k out_dt in (w->t, t_end], from the current step's interpolant. */
static int sample_outputs(W *w, double t_end, int use_interp)
{
    bg_result *r = w->r;
    const bg_options *o = w->o;
    int j, rc;
    if (o->out_dt <= 0.0 || r->nsel <= 0) return 0;
    for (;;) {
        double ts = o->t0 + (double)w->next_out * o->out_dt;
        const double *xs;
        if (ts > t_end + BG_OUT_SNAP * o->out_dt || ts > o->t1 + BG_OUT_SNAP * o->out_dt) break;
        if (w->next_out >= r->out_cap) break;   /* full: later samples cannot be stored either */
        if (halted(w, 1)) return stop_run(w);
        if (use_interp) {
            interp(w, (ts - w->t) / w->h, w->xi);
            xs = w->xi;
        } else {
            xs = w->x;
        }
        input_at(w, ts);
        rc = eval_y(w, ts, xs, w->y);
        if (rc != 0) return out_fail(w, rc, ts, xs, w->y);
        r->out_t[w->next_out] = ts;
        for (j = 0; j < r->nsel; ++j) r->out_y[w->next_out * r->nsel + j] = w->y[r->sel[j]];
        w->next_out++;
        r->n_out = w->next_out < r->out_cap ? w->next_out : r->out_cap;
    }
    return 0;
}

/* ---------------------------------------------------------------- events --------------- */

/* Read the rows of every guard in the current modes: g(0) and g(e_i) - g(0) (exact for an
   affine guard), cached per (guard, mode value). Returns 0, or -1 when a mode value is outside
   the cache (the step then takes the general path). */
static int gl_rows(W *w)
{
    int k, i, ng = w->ng, nx = w->nx, need = 0, rc = 0;
    const int *gm = w->m->guard_mode;
    double *xp, *g0, *g, *G;
    w->gl_ver++;
    for (k = 0; k < ng; ++k) {
        int mv = gm[k] >= 0 ? (int)w->d[gm[k]] : 0;
        if (mv < 0 || mv >= BG_MAX_MODES || (gm[k] >= 0 && (double)mv != w->d[gm[k]])) return -1;
        w->gl_row[k] = k * BG_MAX_MODES + mv;
        if (w->gl_off[w->gl_row[k]] < 0) need = 1;
    }
    if (!need) return 0;
    /* scratch: the probe state, g(0), g(e_i) and the dense ng x nx coefficients */
    xp = calloc((size_t)(nx + 2 * ng) + (size_t)ng * (size_t)nx, sizeof(double));
    if (!xp) return -1;
    g0 = xp + nx; g = g0 + ng; G = g + ng;
    input_at(w, w->t);
    if (w->m->guards(w->t, xp, w->d, w->p, w->u, g0) != 0) rc = -1;
    for (i = 0; i < nx && rc == 0; ++i) {
        xp[i] = 1.0;
        if (w->m->guards(w->t, xp, w->d, w->p, w->u, g) != 0) rc = -1;
        xp[i] = 0.0;
        for (k = 0; k < ng; ++k) G[(size_t)k * (size_t)nx + (size_t)i] = g[k] - g0[k];
    }
    for (k = 0; k < ng && rc == 0; ++k) {
        int r = w->gl_row[k], n = 0;
        if (w->gl_off[r] >= 0) continue;
        for (i = 0; i < nx; ++i) n += G[(size_t)k * (size_t)nx + (size_t)i] != 0.0;
        if (w->gl_nz + n > w->gl_cap) {
            int cap = 2 * (w->gl_nz + n) + 16, *ni;
            double *nc;
            ni = realloc(w->gl_idx, sizeof(int) * (size_t)cap);
            if (ni) w->gl_idx = ni;
            nc = realloc(w->gl_c, sizeof(double) * (size_t)cap);
            if (nc) w->gl_c = nc;
            if (!ni || !nc) { rc = -1; break; }
            nc = realloc(w->gl_ca, sizeof(double) * (size_t)cap);
            if (!nc) { rc = -1; break; }
            w->gl_ca = nc;
            w->gl_cap = cap;
        }
        w->gl_off[r] = w->gl_nz;
        w->gl_cnt[r] = n;
        w->gl_c0[r] = g0[k];
        for (i = 0; i < nx; ++i) {
            double cki = G[(size_t)k * (size_t)nx + (size_t)i];
            if (cki == 0.0) continue;
            w->gl_idx[w->gl_nz] = i;
            if (i >= w->gl_hi) w->gl_hi = i + 1;
            w->gl_c[w->gl_nz] = cki;
            w->gl_ca[w->gl_nz] = fabs(cki);
            w->gl_nz++;
        }
    }
    free(xp);
    return rc;
}

/* Guard k on the current step's interpolant as a quartic in theta (gp[5 k .. 5 k + 4]), from its
   row and the stages: DOPRI5: x + th (r1 + s (r2 + th (r3 + s r4))), s = 1 - th; RK4: the cubic
   Hermite. */
static void gpoly_row(W *w, int k)
{
    int dopri = w->o->method == BG_DOPRI5;
    double h = w->h;
    BG_CR x = w->x;
    BG_CR x1 = w->x1;
    BG_CR f0 = w->f0;
    BG_CR f1 = w->f1;
    const int *restrict gidx = w->gl_idx;
    BG_CR gc = w->gl_c;
    int r = w->gl_row[k], q, o = w->gl_off[r], n = w->gl_cnt[r];
    double X0 = 0.0, X1 = 0.0, F0 = 0.0, F1 = 0.0, *c = w->gp + 5 * k;
    for (q = o; q < o + n; ++q) {
        int i = gidx[q];
        double a = gc[q];
        X0 += a * x[i]; X1 += a * x1[i]; F0 += a * f0[i]; F1 += a * f1[i];
    }
    if (dopri) {
        BG_CR k3 = w->k[2];
        BG_CR k4 = w->k[3];
        BG_CR k5 = w->k[4];
        BG_CR k6 = w->k[5];
        double K3 = 0.0, K4 = 0.0, K5 = 0.0, K6 = 0.0, r1, r2, r3, r4;
        for (q = o; q < o + n; ++q) {
            int i = gidx[q];
            double a = gc[q];
            K3 += a * k3[i]; K4 += a * k4[i]; K5 += a * k5[i]; K6 += a * k6[i];
        }
        r1 = X1 - X0;
        r2 = h * F0 - r1;
        r3 = r1 - h * F1 - r2;
        r4 = h * (dd1 * F0 + dd3 * K3 + dd4 * K4 + dd5 * K5 + dd6 * K6 + dd7 * F1);
        dense_mono(r1, r2, r3, r4, c);
    } else {
        hermite3_mono(X0, h * F0, X1, h * F1, c);
        c[4] = 0.0;
    }
    /* the value at theta = 0 is the guard's own at the step start (g0, the generated guard code),
       not the row's c0 + sum a_i x_i: the row's coefficients are read by differences and carry
       their rounding (a friction band's edge, -V - eps at a restart: the row gave -1.1e-16 where
       the guard was +8.7e-19 and rising; Illinois took the first interior iterate, <= 0 on the
       row, as a root at theta 1.5e-14, the edge was crossed at once and the band force overshot
       mu N by 1.9e-3 for 4 ms). The scan's samples at 0 and the polynomial now agree. */
    c[0] = w->g0[k];
    w->gp_stamp[k] = w->gp_step;
}

/* The rows of the current modes, read on first use after events (w->gl_valid cleared): 0, or -1
   when a mode value is outside the cache (the step then takes the general path). */
static int gpoly_rows(W *w)
{
    if (w->gp_ready < 0) return -1;
    if (!w->gl_valid) {
        if (gl_rows(w) != 0) { w->gp_ready = -1; return -1; }
        w->gl_valid = 1;
    }
    return 0;
}

/* Guard k's polynomial of the current step, formed on first use (a scan reads only the guards
   that can change sign in the step, issue 26): 0, or -1 (the general path). */
static inline int gpoly_need(W *w, int k)
{
    if (w->gp_ready == 1 || w->gp_stamp[k] == w->gp_step) return 0;
    if (gpoly_rows(w) != 0) return -1;
    gpoly_row(w, k);
    return 0;
}

/* Every guard's polynomial of the current step (before an event's location overwrites the
   stages): 0, or -1. */
static int gpoly_prepare(W *w)
{
    int k;
    if (w->gp_ready == 1) return 0;
    if (gpoly_rows(w) != 0) return -1;
    for (k = 0; k < w->ng; ++k)
        if (w->gp_stamp[k] != w->gp_step) gpoly_row(w, k);
    w->gp_ready = 1;
    return 0;
}

/* Guard k at theta of the current step: the quartic when every guard is linear, else the guards
   evaluated on the interpolated state. */
static double guard_at(W *w, double th, int k)
{
    if (w->gfast && gpoly_need(w, k) == 0) {
        const double *c = w->gp + 5 * k;
        return c[0] + th * (c[1] + th * (c[2] + th * (c[3] + th * c[4])));
    }
    interp(w, th, w->xi);
    eval_g(w, w->t + th * w->h, w->xi, w->gi);
    return w->gi[k];
}

/* Illinois on phi(theta) = g_k(interp(theta)) with phi(a) > 0 >= phi(b); returns the
   upper end (the first theta at which the guard is <= 0, to the tolerance). */
static double illinois(W *w, int k, double a, double fa, double b, double fb)
{
    int it, side = 0;
    double tol = w->o->event_tol / (w->h > 0 ? w->h : 1.0);
    if (tol < BG_ILLINOIS_TOL_MIN) tol = BG_ILLINOIS_TOL_MIN;
    for (it = 0; it < BG_ILLINOIS_MAXIT && b - a > tol; ++it) {
        double c = (a * fb - b * fa) / (fb - fa);
        double fc;
        if (!(c > a && c < b)) c = 0.5 * (a + b);
        fc = guard_at(w, c, k);
        if (fc <= 0.0) {
            b = c; fb = fc;
            if (side == -1) fa *= 0.5;
            side = -1;
        } else {
            a = c; fa = fc;
            if (side == 1) fb *= 0.5;
            side = 1;
        }
    }
    return b;
}

/* A guard k that is <= 0 at the restart (disarmed) and negative at the first scan point th1:
   does it first rise into the new mode (a grazing of its switching surface)? The restart state
   lies on the surface to rounding, so the guard's sign just after the restart decides: rising
   (rate > 0 at theta = 0) and positive at one of the probes th1 2^-i (i = 1..BG_GRAZE_PROBES),
   it is armed and its crossing is bracketed by the largest positive probe and the next probe
   above it (th1 at most); returns 1 and the bracket. Otherwise (falling, or staying <= 0 at
   every probe: the guard really is negative after the restart, e.g. a gap that has just closed)
   returns 0 and the guard fires at the restart. Without this the two sides of a surface whose
   guards are each other's negatives (a friction band's edge |v| = eps) fire in turn at one
   instant, each restart state on the wrong side by a rounding unit: time never advances. */
static int graze_probe(W *w, int k, double th1, double g1, double *a, double *ga, double *b, double *gb)
{
    int i;
    double rate, hi = th1, ghi = g1;
    if (w->gfast && gpoly_need(w, k) == 0)
        rate = w->gp[5 * k + 1];              /* d g / d theta at 0 of the quartic */
    else
        rate = guard_at(w, BG_NEWTON_FD * th1, k) - w->g0[k];
    if (!(rate > 0.0)) return 0;
    for (i = 1; i <= BG_GRAZE_PROBES; ++i) {
        double th = th1 * ldexp(1.0, -i), g = guard_at(w, th, k);
        if (g > 0.0) { *a = th; *ga = g; *b = hi; *gb = ghi; return 1; }
        hi = th; ghi = g;
    }
    return 0;
}

/* A dip of armed guard k below 0 between samples, with the guard positive at all three of
   (tpp, gpp) < (tp, gp) < (tc, gc) (theta of the current step; tpp < 0: a sample of the previous
   step) and gp their smallest: the vertex of the parabola through them. When the vertex lies in
   (max(0, tpp), tc) at a value <= 0 and the guard on the interpolant is <= 0 there, the crossing
   is the root between the sample left of the vertex and the vertex: returns 1 with it and that
   left end. A friction bearing's relative velocity that overshoots the band's far edge for a
   fifth of a millisecond, inside one scan interval, was missed (its band force c V 0.27 % above
   mu N); the peaks' own parabola saw it. */
static int dip(W *w, int k, double tpp, double gpp, double tp, double gp, double tc, double gc, double *root,
               double *left)
{
    double h0 = tp - tpp, h1 = tc - tp, d1, d2, aa, bb, tv, gv, ta, ga;
    if (!(gp < gpp && gp <= gc && gp > 0.0) || !(h0 > 0.0 && h1 > 0.0)) return 0;
    d1 = (gp - gpp) / h0;
    d2 = (gc - gp) / h1;
    aa = (d2 - d1) / (h0 + h1);
    bb = (d1 * h1 + d2 * h0) / (h0 + h1);
    if (!(aa > 0.0) || gp - bb * bb / (4.0 * aa) > 0.0) return 0;
    tv = tp - bb / (2.0 * aa);
    if (!(tv > (tpp > 0.0 ? tpp : 0.0) && tv < tc)) return 0;
    gv = guard_at(w, tv, k);
    if (gv > 0.0) return 0;
    if (tv < tp) { ta = tpp; ga = gpp; } else { ta = tp; ga = gp; }
    *root = illinois(w, k, ta, ga, tv, gv);
    *left = ta;
    return 1;
}

/* Lazy interior scans (DOPRI5, every guard linear, n_scan > 0). On the step's interpolant
   x(theta) = x0 + theta r1 + theta s (r2 + theta (r3 + s r4)), s = 1 - theta, each state lies within
   dev_i = |r2| / 4 + 4 |r3| / 27 + |r4| / 16 of its chord x0 + theta r1 (the largest theta s,
   theta^2 s and theta^2 s^2 on [0, 1]), so an affine guard g = c0 + C x lies above
   min(g(x0), g(x1)) - |C| dev on the whole step. A guard armed, positive at the step end and above
   0 by that bound (with room for rounding: 1e-12 of its terms) cannot fire, be armed or dip in the
   step. When every guard is such, the scan points and the guard polynomials are skipped (most
   steps): returns 1, with the state at the last scan point in w->xS (the guards there, the earlier
   sample of the next step's first interval, are read from it only when that step is scanned:
   gS_fill; the dense output itself is formed only when something reads the interpolant:
   prepare_dense). Else returns 0 with the others, the candidates, in w->cand / w->ncand: the scan
   reads only them and forms only their polynomials (issue 26: the lean baseline's rule; 1 to 3 of
   the reference bridge's 19 guards), the state at the last scan point in w->xN. Without the
   bound (RK4, a guard not affine, n_scan 0) every guard is a candidate. */
static int quiet_step(W *w)
{
    int i, k, n = w->nint, ng = w->ng, npts = w->nscan + 1, hi;
    double h = w->h, th = (double)(npts - 1) / (double)npts;
    const int *restrict gidx, *restrict grow = w->gl_row, *restrict goff, *restrict gcnt;
    BG_CR g0 = w->g0;
    BG_CR g1 = w->g1;
    BG_CR dev = w->dev;
    int *restrict cand = w->cand_buf, nc = 0;
    w->cand = w->cand_all;            /* by default the scan reads every guard */
    w->ncand = ng;
    if (!w->gfast || w->o->method != BG_DOPRI5 || w->nscan <= 0) return 0;
    if (!w->gl_valid) {
        if (gl_rows(w) != 0) return 0;
        w->gl_valid = 1;
    }
    dense_bound(n, h, w->x, w->x1, w->f0, w->f1, w->k[2], w->k[3], w->k[4], w->k[5], w->dev, w->xN, th);
    /* the states past nint (not integrated) that some row reads: on no chord, at their values */
    for (i = n, hi = w->gl_hi; i < hi; ++i) { w->dev[i] = BG_HERMITE_SLACK * 2.0 * fabs(w->x[i]); w->xN[i] = w->x[i]; }
    gidx = w->gl_idx; goff = w->gl_off; gcnt = w->gl_cnt;
    if (w->ga_ver != w->gl_ver) {
        /* the table of the current rows: a positive constant guard (an inactive slot) is armed at
           every restart and can never change sign */
        w->ga_n = 0;
        for (k = 0; k < ng; ++k) {
            int r = grow[k];
            if (goff[r] >= 0 && gcnt[r] == 0 && w->gl_c0[r] > 0.0) continue;
            w->ga_k[w->ga_n] = k;
            w->ga_off[w->ga_n] = goff[r];
            w->ga_cnt[w->ga_n] = gcnt[r];
            w->ga_c0a[w->ga_n] = fabs(w->gl_c0[r]);
            w->ga_n++;
        }
        w->ga_ver = w->gl_ver;
    }
    {
        const int *restrict ak = w->ga_k, *restrict aoff = w->ga_off, *restrict acnt = w->ga_cnt;
        BG_CR ac0 = w->ga_c0a;
        BG_CR gca = w->gl_ca;
        int na = w->ga_n, a;
        for (a = 0; a < na; ++a) {
            int q, o = aoff[a], e = aoff[a] + acnt[a];
            double sd = BG_HERMITE_SLACK * ac0[a], lo;
            k = ak[a];
            if (!w->armed[k] || !(g1[k] > 0.0)) { cand[nc++] = k; continue; }
            lo = g0[k] < g1[k] ? g0[k] : g1[k];
            /* lo - |C| d > slack (|c0| + |C| (|x| + |x1|) + |C| d): dev holds both weights */
            for (q = o; q < e; ++q) sd += gca[q] * dev[gidx[q]];
            if (!(lo > sd)) cand[nc++] = k;
        }
    }
    if (nc > 0) {
        /* partly quiet: the scan reads the candidates only; the others, above 0 on the whole
           step by their bound, cannot fire, be armed or dip in it (their samples at the last
           scan point are read from w->xN at the end of the scan, find_event) */
        w->cand = cand;
        w->ncand = nc;
        return 0;
    }
    /* quiet: its last scan point is the earlier sample of the next step (the previous quiet step's
       stays in w->xS until then: a step that is not quiet reads it, gS_fill) */
    { double *sw = w->xS; w->xS = w->xN; w->xN = sw; }
    return 1;
}

/* Affine guard k at the state x from its row of the current modes. */
static double gl_value(const W *w, int k, const double *x)
{
    int q, r = w->gl_row[k];
    double g = w->gl_c0[r];
    for (q = w->gl_off[r]; q < w->gl_off[r] + w->gl_cnt[r]; ++q) g += w->gl_c[q] * x[w->gl_idx[q]];
    return g;
}

/* The guards at the last scan point of a quiet step (w->xS, the rows of the current modes):
   the earlier sample of this step's first interval (dip()). */
static void gS_fill(W *w)
{
    int k;
    for (k = 0; k < w->ng; ++k) w->gS[k] = gl_value(w, k, w->xS);
}

/* n_scan 0 (the step end the only sample; RK4's default): find_event's outcome in one pass when
   the step has nothing for its scan to decide, i.e. no guard that fires at the restart (disarmed,
   <= 0 at the start and < 0 at the end), none armed and <= 0 at the end, none armed whose middle
   sample of the last three (the start's) is the lowest (a dip to look for) and no zero-start
   bracket pending. Then the scan would arm every guard not <= 0 at the end, find no event and keep
   the start's guards as the earlier sample of the next step (tS = t): written here, the same
   values. Returns 1 then (999 of 1000 RK4 steps of the reference bridge), else 0 (find_event
   scans; it sets loc_armed again). Issue 26: find_event's three copies and two passes at every
   step made the integrator's own loop 1.5 times the cost of this one (RK4, first 4 s of the
   reference record: 181.5 -> 121.9 M instructions). */
static int quiet_end(W *w)
{
    int k, ng = w->ng, have_pp = (w->tS - w->t) / w->h == (w->tS - w->t) / w->h;
    const unsigned char *restrict armed = w->armed;
    unsigned char *restrict la = w->loc_armed;
    BG_CR g0 = w->g0;
    BG_CR g1 = w->g1;
    BG_CR gs = w->gS;
    if (w->zs_any) return 0;           /* (gS_lazy is never set here: only a step with interior scan points is lazy) */
    for (k = 0; k < ng; ++k) {
        double q = g1[k], p = g0[k];
        if (armed[k]) {
            if (q <= 0.0) return 0;                                  /* a crossing */
            if (((p < gs[k]) & (p <= q)) && have_pp) return 0;       /* a dip to look for */
            la[k] = 1;
        } else {
            if ((p <= 0.0) & (q < 0.0)) return 0;                     /* fires at the restart */
            la[k] = (unsigned char)!(q <= 0.0);
        }
    }
    memcpy(w->gS, w->g0, sizeof(double) * (size_t)ng);
    w->tS = w->t;
    w->cand = w->cand_all;
    w->ncand = ng;
    return 1;
}

/* Scan the attempted step for the earliest guard event.
   Returns 1 with *kk and *th (theta in [0, 1]) when an event occurs, else 0 (-1: halted, see
   halted()); loc_armed receives the armed flags valid at the end of the step. Besides the sign
   changes at the scan points, a guard that stays positive at three consecutive samples but
   whose parabola through them dips below 0 is looked for between them (dip()). */
static int find_event(W *w, int *kk, double *th, double *th_lo_out)
{
    int j, k, q, nc, ng = w->ng, npts = w->nscan + 1;
    const int *cl;
    double th_prev = 0.0, th_pp = (w->tS - w->t) / w->h;    /* NaN: no earlier sample */
    /* three rotating buffers (the samples at th_pp, th_prev, thj): gA, gB and gS, which holds the
       previous step's last interior sample; at the end gS is the one at this step's */
    double *gprev = w->gA, *gcur = w->gB, *gpp = w->gS;
    int have_pp;
    if (npts == 1 && ng > 0 && quiet_end(w)) return 0;
    memcpy(w->loc_armed, w->armed, (size_t)ng);
    if (ng == 0) return 0;
    if (quiet_step(w)) {
        w->tS = w->t + (double)w->nscan / (double)npts * w->h;
        w->gS_lazy = 1;
        return 0;
    }
    if (w->gS_lazy) {
        w->gS_lazy = 0;
        if (th_pp == th_pp && w->gl_valid) gS_fill(w);
        else th_pp = NAN;
    }
    have_pp = th_pp == th_pp;
    cl = w->cand;                 /* the guards that can change sign in the step (quiet_step) */
    nc = w->ncand;
    if (w->zs_any) { memset(w->zs, 0, (size_t)ng); w->zs_any = 0; }
    memcpy(gprev, w->g0, sizeof(double) * (size_t)ng);
    for (j = 1; j <= npts; ++j) {
        double thj = (double)j / (double)npts;
        double best = 2.0, best_lo = th_prev;
        int bestk = -1, found = 0, ndip = 0, nnew = 0;
        if (j == npts) {
            memcpy(gcur, w->g1, sizeof(double) * (size_t)ng);
        } else {
            if (halted(w, 1)) return -1;
            if (w->gfast && gpoly_rows(w) == 0) {
                for (q = 0; q < nc; ++q) {
                    const double *c;
                    k = cl[q];
                    /* gpoly_need's test inline (gpoly_rows was checked above, once for the scan point) */
                    if (w->gp_ready != 1 && w->gp_stamp[k] != w->gp_step) gpoly_row(w, k);
                    c = w->gp + 5 * k;
                    gcur[k] = c[0] + thj * (c[1] + thj * (c[2] + thj * (c[3] + thj * c[4])));
                }
            } else {
                interp(w, thj, w->xi);
                eval_g(w, w->t + thj * w->h, w->xi, gcur);
            }
        }
        /* zero-start guards that are negative at the first scan point fire at the restart time
           unless they first rise into the new mode (graze_probe: armed, located below); one that
           stays exactly 0, e.g. an element at rest on its switching surface, does not fire */
        if (j == 1) {
            for (q = 0; q < nc; ++q) {
                k = cl[q];
                if (!w->loc_armed[k] && w->g0[k] <= 0.0 && gcur[k] < 0.0) {
                    /* gprev is w->gA: guard_at does not touch it */
                    if (graze_probe(w, k, thj, gcur[k], &w->zs_a[k], &w->zs_ga[k], &w->zs_b[k], &w->zs_gb[k])) {
                        w->zs[k] = 1;
                        w->zs_any = 1;
                        w->loc_armed[k] = 1;
                        continue;
                    }
                    *kk = k; *th = 0.0; *th_lo_out = 0.0;
                    return 1;
                }
            }
        }
        /* one pass: an armed guard <= 0 is a crossing; a positive one is armed (undone below when
           this interval holds an event) and, when the middle sample is its lowest, may dip */
        for (q = 0; q < nc; ++q) {
            k = cl[q];
            if (gcur[k] <= 0.0) found |= w->loc_armed[k];
            else if (w->loc_armed[k]) ndip |= (gprev[k] < gpp[k]) & (gprev[k] <= gcur[k]);
            else { w->loc_armed[k] = 1; w->newk[nnew++] = k; }
        }
        if (found) {
            /* locate every candidate in (th_prev, thj]; keep the earliest (lowest index on ties) */
            for (q = 0; q < nc; ++q) {
                double root, fa, lo = th_prev;
                k = cl[q];
                if (!(w->loc_armed[k] && gcur[k] <= 0.0)) continue;
                fa = gprev[k] > 0.0 ? gprev[k] : BG_TINY_POSITIVE;
                if (j == 1 && w->zs[k]) {
                    lo = w->zs_a[k];
                    root = illinois(w, k, lo, w->zs_ga[k], w->zs_b[k], w->zs_gb[k]);
                }
                else if (gcur[k] == 0.0 && thj == 1.0) root = 1.0;
                else root = illinois(w, k, th_prev, fa, thj, gcur[k]);
                if (root < best) { best = root; bestk = k; best_lo = lo; }
            }
        }
        /* dips between three positive samples (the middle one the lowest; not a guard armed only
           at this scan point: it was <= 0 before) */
        if (ndip && have_pp) {
            for (q = 0; q < nc; ++q) {
                double root, left;
                k = cl[q];
                if (!w->loc_armed[k] || !(gcur[k] > 0.0) || !(gprev[k] < gpp[k]) || !(gprev[k] > 0.0)) continue;
                if (dip(w, k, th_pp, gpp[k], th_prev, gprev[k], thj, gcur[k], &root, &left) &&
                    (root < best || (root == best && k < bestk))) {
                    best = root; bestk = k; best_lo = left;
                }
            }
        }
        if (bestk >= 0) {
            /* the armed flags at the event are those before this scan point */
            while (nnew > 0) w->loc_armed[w->newk[--nnew]] = 0;
            *kk = bestk;
            *th = best;
            *th_lo_out = best_lo;
            return 1;
        }
        { double *s = gpp; gpp = gprev; gprev = gcur; gcur = s; }
        th_pp = th_prev;
        th_prev = thj;
        have_pp = 1;
    }
    /* no event: the last interior sample (theta th_pp) is the earlier sample of the next step; the
       guards not scanned (a partly quiet step) take theirs from the state there (w->xN, the same
       theta) */
    if (nc < ng) {
        for (k = 0, q = 0; k < ng; ++k) {
            if (q < nc && cl[q] == k) { ++q; continue; }
            gpp[k] = gl_value(w, k, w->xN);
        }
    }
    w->gS = gpp; w->gA = gprev; w->gB = gcur;
    w->tS = w->t + th_pp * w->h;
    return 0;
}

static int step_to(W *w, double tau)
{
    if (w->o->method == BG_DOPRI5) return dopri5_step(w, tau, w->xe, NULL, NULL);
    return rk4_step(w, tau, w->xe);
}

/* Step-map refinement: Newton on tau -> g_k(step(x, tau)), the derivative taken from the
   interpolant, kept inside (lo, h] with lo the left end of the scan bracket (theta_lo h).
   The interpolant can place the root late: on a long step the guard of the step map can already
   be negative at lo (a friction band's edge passed 0.3 ms before the located point, the band
   force c V 0.48 % above mu N). When Newton leaves the bracket below lo for a guard that was
   armed and positive at the step start, the step map is read at lo: negative there, the bracket
   is widened to (0, lo] (g(0) = g0 > 0) and Newton goes on from lo; positive, the next iterate is
   the secant between lo and tau. Leaves the state at t + tau in w->xe. */
static int refine(W *w, int k, double th, double th_lo, double *tau_out)
{
    double h = w->h, tau = th * h, lo = th_lo * h, glo = 0.0, hi = h, ghi = 0.0, t_xe, tau_p = NAN, g_p = NAN;
    double taken = 0.0;            /* the last correction taken (s) */
    int it, rc, maxit = BG_NEWTON_MAXIT, bracketed = 0, located = 0;
    int widen = lo > 0.0 && w->armed[k] && w->g0[k] > 0.0;
    if ((rc = step_to(w, tau)) != 0) return rc;
    t_xe = tau;                    /* w->xe holds the step map at t_xe */
    for (it = 0; it < maxit; ++it) {
        double gk, dg, a, b, tnew;
        eval_g(w, w->t + tau, w->xe, w->gi);
        gk = w->gi[k];
        if (gk == 0.0) { located = 1; break; }
        if (bracketed) {           /* keep g(lo) > 0 >= g(hi) on the step map */
            if (gk > 0.0) { lo = tau; glo = gk; }
            else { hi = tau; ghi = gk; }
        }
        a = tau / h - BG_NEWTON_FD;
        b = tau / h + BG_NEWTON_FD;
        if (a < 0.0) a = 0.0;
        if (b > 1.0) b = 1.0;
        dg = (guard_at(w, b, k) - guard_at(w, a, k)) / ((b - a) * h);
        if (it > 0 && tau != tau_p) {
            /* from the second iterate on, the secant of the step map's own last two values: the
               interpolant's slope differs from the step map's (by 8 % on a 3.1 ms step where a
               friction band's edge is grazed, V' = 0.013 m/s^2), and Newton on it converges only
               linearly (a factor 0.085 per iteration: 4 iterations left the guard 2.5e-11 on the
               old side, the event 1.8 ns early, and the new mode's exit guard fired at the
               restart); the secant converges superlinearly. Kept only when of the interpolant's
               sign (a secant across a kink of the guard is not its slope). */
            double ds = (gk - g_p) / (tau - tau_p);
            if (ds * dg > 0.0) dg = ds;
        }
        tau_p = tau;
        g_p = gk;
        tnew = fabs(dg) > 0.0 ? tau - gk / dg : NAN;
        if (!bracketed && widen && gk < 0.0 && tau > lo && !(tnew > lo)) {
            /* Newton leaves the scan bracket below lo: read the step map at lo */
            double glo_read, lo_old = lo;
            widen = 0;
            maxit += BG_WIDEN_MAXIT;
            if ((rc = step_to(w, lo)) != 0) return rc;
            t_xe = lo;
            eval_g(w, w->t + lo, w->xe, w->gi);
            glo_read = w->gi[k];
            bracketed = 1;
            if (glo_read > 0.0) { glo = glo_read; hi = tau; ghi = gk; }   /* the root is in (lo, tau] */
            else {                                                          /* in (0, lo] */
                lo = 0.0; glo = w->g0[k]; hi = tau = lo_old; ghi = gk = glo_read;
                tau_p = tau; g_p = gk;          /* the step map's latest value, for the next secant */
            }
            tnew = NAN;
        }
        if (bracketed && !(tnew > lo && tnew < hi)) {
            /* regula falsi on the bracket, else its midpoint */
            tnew = glo != ghi ? lo + (hi - lo) * glo / (glo - ghi) : 0.5 * (lo + hi);
            if (!(tnew > lo && tnew < hi)) tnew = 0.5 * (lo + hi);
        }
        if (!(tnew > lo && tnew <= h)) break;
        if (fabs(tnew - tau) <= w->o->event_tol) {
            located = 1;
            /* located to event_tol; a last correction below the resolution of the time itself
               (2 ulp of t + tau) moves the event state by less than its rate times that: the step
               map at tau is kept (no redo of the step, 6 rhs calls; 3.9 % of a run's instructions) */
            if (fabs(tnew - tau) > 2.0 * DBL_EPSILON * fabs(w->t + tau)) {
                tau = tnew;
            }
            break;
        }
        taken = fabs(tnew - tau);
        tau = tnew;
        if ((rc = step_to(w, tau)) != 0) return rc;
        t_xe = tau;
    }
    /* not located to event_tol (the iterations ran out, or Newton left the bracket): the event time
       is uncertain by about the last correction taken, at most BG_LOC_UNC_MAX (sign_dt) */
    w->loc_unc = located ? 0.0 : (taken < BG_LOC_UNC_MAX ? taken : BG_LOC_UNC_MAX);
    if (t_xe != tau && (rc = step_to(w, tau)) != 0) return rc;
    *tau_out = tau;
    return 0;
}

static void log_event(W *w, int k, int mb, int ma)
{
    bg_result *r = w->r;
    long n = r->n_events;
    if (n < r->ev_cap) {
        r->ev_t[n] = w->t;
        r->ev_guard[n] = k;
        r->ev_mode_before[n] = mb;
        r->ev_mode_after[n] = ma;
    }
    if (r->ev_count && mb >= 0 && mb < BG_MAX_MODES) r->ev_count[k * BG_MAX_MODES + mb]++;
    r->n_events = n + 1;
}

/* Apply the jump of guard k0 at (w->t, w->x) and every simultaneous or cascading event. */
static int process_events(W *w, int k0, int *cascade)
{
    int k, ng = w->ng, rc;
    const int *gm = w->m->guard_mode;
    eval_g(w, w->t, w->x, w->ge);
    for (k = 0; k < ng; ++k) w->due[k] = (unsigned char)(w->armed[k] && w->ge[k] <= 0.0);
    w->due[k0] = 1;
    for (;;) {
        int kk = -1, mi, mb, ma;
        for (k = 0; k < ng; ++k)
            if (w->due[k]) { kk = k; break; }
        if (kk < 0) break;
        if (++(*cascade) > w->o->max_cascade) {
            char msg[200];
            snprintf(msg, sizeof msg, "event cascade: more than %d events at t = %.17g s (last guard %d in mode %d)",
                     w->o->max_cascade, w->t, kk, gm[kk] >= 0 ? (int)w->d[gm[kk]] : -1);
            return fail(w, BG_ERR_CASCADE, "jump", w->t, w->x, msg);
        }
        mi = gm[kk];
        mb = mi >= 0 ? (int)w->d[mi] : -1;
        input_at(w, w->t);
        rc = w->m->jump(kk, w->t, w->x, w->d, w->p, w->u);
        if (rc < 0) {
            char msg[200];
            snprintf(msg, sizeof msg, "jump of guard %d failed (code %d) at t = %.17g s", kk, rc, w->t);
            return fail(w, BG_ERR_JUMP, "jump", w->t, w->x, msg);
        }
        ma = mi >= 0 ? (int)w->d[mi] : -1;
        w->gl_valid = 0;       /* the guard rows follow the modes */
        log_event(w, kk, mb, ma);
        eval_g(w, w->t, w->x, w->ge);
        for (k = 0; k < ng; ++k) {
            if (gm[k] == mi) {
                w->armed[k] = (unsigned char)(w->ge[k] > 0.0);
                w->due[k] = 0;
            } else {
                w->due[k] = (unsigned char)(w->armed[k] && w->ge[k] <= 0.0);
            }
        }
    }
    memcpy(w->g0, w->ge, sizeof(double) * (size_t)ng);
    /* a restart as at a step end: every guard positive here is armed (one of another element that
       was still disarmed from its own earlier restart, and became positive before this event,
       would otherwise miss its next crossing: a friction bearing passed its whole band unseen) */
    for (k = 0; k < ng; ++k) if (w->g0[k] > 0.0) w->armed[k] = 1;
    return 0;
}

/* The time within which a restart guard's rate brings it back to 0 (it lies on its surface):
   max(BG_SIGN_DT, 10 event_tol), s. */
static double sign_dt(const W *w)
{
    double dt = w->o->event_tol * 10.0 > BG_SIGN_DT ? w->o->event_tol * 10.0 : BG_SIGN_DT;
    /* an event that refine could not locate to event_tol is uncertain by about its last correction
       taken (w->loc_unc, at most BG_LOC_UNC_MAX: a root near a velocity's minimum on an RK4 step map,
       4e-7 s after 4 iterations): a guard its rate brings back to 0 within 10 times that lies on its
       surface. Without this a shear key unloaded there with Delta' = -9.6e-7 m/s rising at
       126 m/s^2 (back to 0 in 7.6 ns), yielded again at once, unloaded again: 64 events at one
       instant, and the run stopped (an event cascade; 5 of 16 RK4 runs of skew_single under
       independent support motions) */
    if (10.0 * w->loc_unc > dt) dt = 10.0 * w->loc_unc;
    return dt;
}

/* A guard that is disarmed at a restart and negative there by more than the restart's own
   uncertainty is a real sign: the new mode does not hold (an exact-friction bearing that sticks
   where the force that would hold it is beyond mu_s N, 2.7 % here, and must slip back at once).
   find_event fires such a guard only when it is still negative at the first scan point; on a
   long step it can rise above 0 by then, and the mode that does not hold was kept (the block
   stuck instead of slipping back for 13 ms). A restart value is taken as a real sign when the
   guard is rising (a falling or flat one is left to find_event, where it fires at the restart
   if negative at the first scan point) and it is below both
     - minus its rate times max(BG_SIGN_DT, 10 event_tol): the event time is located to
       event_tol, so a guard that lies on its surface to that precision (the other side of a
       friction band's edge) is within that of 0; and
     - minus BG_SIGN_ULPS rounding units of its terms (the sum of |c0| and |C_i x_i| of an affine
       guard, else of |g(x) - g(x with x_i = 0)| and |g(x, u) - g(x, 0)|, at most nx + 2 guard
       calls, only for a guard that passed the first test): a guard set to 0 by the jump itself
       (the stick velocity) is 0 to rounding.
   Returns the first such guard, or -1 (the guards at the restart in w->g0, the rate from w->f0). */
static int breakaway(W *w)
{
    int k, i, ng = w->ng, nx = w->nx, have_rate = 0, have_terms = 0;
    double dt = sign_dt(w);
    double *rate = w->gA, *terms = w->gB, *g = w->gi;
    int fast = 0;
    w->g_rate_ok = 0;
    for (k = 0; k < ng; ++k) {
        double rk;
        if (w->armed[k] || !(w->g0[k] < 0.0)) continue;
        if (!have_rate) {
            have_rate = 1;
            w->g_rate_ok = 1;
            fast = w->gfast && (w->gl_valid || gl_rows(w) == 0);
            if (fast) {
                int q, j;
                w->gl_valid = 1;
                for (j = 0; j < ng; ++j) {
                    int r = w->gl_row[j];
                    double sr = 0.0, st = fabs(w->gl_c0[r]);
                    for (q = w->gl_off[r]; q < w->gl_off[r] + w->gl_cnt[r]; ++q) {
                        sr += w->gl_c[q] * w->f0[w->gl_idx[q]];
                        st += fabs(w->gl_c[q] * w->x[w->gl_idx[q]]);
                    }
                    rate[j] = sr;
                    terms[j] = st;
                }
                have_terms = 1;
            } else {
                double del = BG_SIGN_FD * (w->h > 0.0 && w->h < 1.0 ? w->h : 1.0);
                for (i = 0; i < nx; ++i) w->xi[i] = w->x[i] + del * w->f0[i];
                if (eval_g(w, w->t + del, w->xi, g) != 0) return -1;
                for (i = 0; i < ng; ++i) rate[i] = (g[i] - w->g0[i]) / del;
            }
        }
        rk = rate[k];
        if (!(rk > 0.0) || !(-w->g0[k] > rk * dt)) continue;
        if (!have_terms) {
            have_terms = 1;
            for (i = 0; i < ng; ++i) terms[i] = fabs(w->g0[i]);
            memcpy(w->xi, w->x, sizeof(double) * (size_t)nx);
            input_at(w, w->t);
            for (i = 0; i <= nx; ++i) {
                int j, rc;
                if (i < nx) {
                    w->xi[i] = 0.0;
                    rc = w->m->guards(w->t, w->xi, w->d, w->p, w->u, g);
                    w->xi[i] = w->x[i];
                } else {
                    rc = w->m->guards(w->t, w->x, w->d, w->p, w->uz, g);
                }
                if (rc != 0) return -1;
                for (j = 0; j < ng; ++j) terms[j] += fabs(w->g0[j] - g[j]);
            }
        }
        if (-w->g0[k] > BG_SIGN_ULPS * DBL_EPSILON * terms[k]) return k;
    }
    return -1;
}

/* ---------------------------------------------------------------- driver --------------- */

/* The run is split as Hairer's dopri5.c and CVODE's root finding are: check_args (what is
   refused before anything is allocated), alloc_w (every buffer, each checked), run_setup (the
   initial state, modes, peaks and outputs), then per step step_begin (bounds, step size),
   step_attempt (the method's step; DOPRI5's rejections), and either step_accept (no event:
   outputs, peaks, the next step size) or event_step (locate_event, to_event, restart), and
   finish (the final state and outputs). */

static void free_w(W *w)
{
    free(w->u); free(w->uz); free(w->vcum); free(w->dcum);
    free(w->x); free(w->d); free(w->f0); free(w->x1); free(w->f1); free(w->xe); free(w->xi);
    free(w->tmp); free(w->eq);
    { int i; for (i = 0; i < 7; ++i) free(w->k[i]); for (i = 0; i < 5; ++i) { free(w->rr[i]); free(w->rrp[i]); } }
    free(w->xprev); free(w->fprev);
    free(w->g0); free(w->g1); free(w->ge); free(w->gi); free(w->gA); free(w->gB); free(w->gS); free(w->newk); free(w->y); free(w->yprev); free(w->ypp); free(w->yv);
    free(w->armed); free(w->due); free(w->loc_armed);
    free(w->zs); free(w->zs_a); free(w->zs_ga); free(w->zs_b); free(w->zs_gb);
    free(w->pk_lin); free(w->pk_nl); free(w->lin_col); free(w->lin_usup); free(w->lin_uidx); free(w->lin_uc); free(w->lin_idx); free(w->lin_c); free(w->lin_c0); free(w->lin_ptr);
    free(w->lin_urow); free(w->lpk);
    free(w->lin_flag);
    free(w->ell_n); free(w->ell_col); free(w->ell_c);
    free(w->ly); free(w->lyd); free(w->ly1); free(w->lyd1); free(w->ew); free(w->ectl);
    free(w->gl_off); free(w->gl_cnt); free(w->gl_c0); free(w->gl_idx); free(w->gl_c); free(w->gl_row); free(w->gp);
    free(w->gl_ca); free(w->ga_k); free(w->ga_off); free(w->ga_cnt); free(w->ga_c0a);
    free(w->gp_stamp); free(w->cand_buf); free(w->cand_all);
    free(w->dev); free(w->xS); free(w->xN); free(w->ws);
}

/* What a run refuses before it allocates anything (BG_ERR_ARGS); sets the step budget. */
static int check_args(W *w, const double *x0)
{
    const bg_options *o = w->o;
    bg_result *r = w->r;
    if (o->method == BG_RK4 && !(o->h > 0.0 && isfinite(o->h))) return fail(w, BG_ERR_ARGS, "bg_integrate", o->t0, x0, "RK4 needs a finite h > 0");
    if (!(isfinite(o->t0) && isfinite(o->t1))) return fail(w, BG_ERR_ARGS, "bg_integrate", o->t0, x0, "t0 and t1 must be finite");
    if (o->max_steps < 0) return fail(w, BG_ERR_ARGS, "bg_integrate", o->t0, x0, "max_steps must be >= 0 (0: the default budget)");
    if (!(o->max_wall >= 0.0)) return fail(w, BG_ERR_ARGS, "bg_integrate", o->t0, x0, "max_wall must be >= 0 s (0: none)");
    if (o->energy_err < 0 || o->energy_err > 2)
        return fail(w, BG_ERR_ARGS, "bg_integrate", o->t0, x0, "energy_err must be 0, 1 or 2");
    w->budget = step_budget(o);
    r->max_steps = w->budget;
    if (o->max_wall > 0.0) { w->wall0 = wall_now(); w->wall_on = 1; }
    if (w->in->nsamp > 0 && !(w->in->dt > 0.0)) return fail(w, BG_ERR_ARGS, "bg_integrate", o->t0, x0, "record dt must be > 0");
    return 0;
}

/* Every buffer of a run, zeroed. Returns 0, or BG_ERR_ALLOC (the result filled in) with every
   buffer freed when any one of them could not be had. */
static int alloc_w(W *w)
{
    const bg_model *m = w->m;
    size_t nx = (size_t)m->nx, ng = (size_t)m->ng, ny = (size_t)m->ny, D = sizeof(double);
    size_t nu = (size_t)(m->nu > 3 * m->nsup ? m->nu : 3 * m->nsup), ns = (size_t)(w->in->nsamp * m->nsup);
    int i, ok = 1;
#define BG_ALLOC(ptr, n, size) (ok &= ((ptr) = zalloc((n), (size))) != NULL)
    BG_ALLOC(w->u, nu, D); BG_ALLOC(w->uz, nu, D);   /* uz stays 0 */
    BG_ALLOC(w->vcum, ns, D); BG_ALLOC(w->dcum, ns, D);
    BG_ALLOC(w->x, nx, D); BG_ALLOC(w->d, (size_t)m->nd, D); BG_ALLOC(w->f0, nx, D); BG_ALLOC(w->x1, nx, D);
    BG_ALLOC(w->f1, nx, D); BG_ALLOC(w->xe, nx, D); BG_ALLOC(w->xi, nx, D); BG_ALLOC(w->tmp, nx, D);
    BG_ALLOC(w->eq, nx, D);
    for (i = 0; i < 7; ++i) BG_ALLOC(w->k[i], nx, D);
    for (i = 0; i < 5; ++i) BG_ALLOC(w->rr[i], nx, D);
    for (i = 1; i < 5; ++i) BG_ALLOC(w->rrp[i], nx, D);
    BG_ALLOC(w->xprev, nx, D); BG_ALLOC(w->fprev, nx, D);
    BG_ALLOC(w->g0, ng, D); BG_ALLOC(w->g1, ng, D); BG_ALLOC(w->ge, ng, D); BG_ALLOC(w->gi, ng, D);
    BG_ALLOC(w->gA, ng, D); BG_ALLOC(w->gB, ng, D); BG_ALLOC(w->gS, ng, D); BG_ALLOC(w->newk, ng, sizeof(int));
    BG_ALLOC(w->y, ny, D); BG_ALLOC(w->yprev, ny, D); BG_ALLOC(w->ypp, ny, D); BG_ALLOC(w->yv, ny, D);
    BG_ALLOC(w->armed, ng, 1); BG_ALLOC(w->due, ng, 1); BG_ALLOC(w->loc_armed, ng, 1); BG_ALLOC(w->zs, ng, 1);
    BG_ALLOC(w->zs_a, ng, D); BG_ALLOC(w->zs_ga, ng, D); BG_ALLOC(w->zs_b, ng, D); BG_ALLOC(w->zs_gb, ng, D);
    BG_ALLOC(w->pk_lin, ny, sizeof(int)); BG_ALLOC(w->pk_nl, ny, sizeof(int)); BG_ALLOC(w->lin_c0, ny + BG_LIN_LANES, D);
    BG_ALLOC(w->ly, ny + BG_LIN_LANES, D); BG_ALLOC(w->lyd, ny + BG_LIN_LANES, D);
    BG_ALLOC(w->ly1, ny + BG_LIN_LANES, D); BG_ALLOC(w->lyd1, ny + BG_LIN_LANES, D);
    BG_ALLOC(w->ew, nx, D); BG_ALLOC(w->ectl, nx, sizeof(int));
    if (w->rhs_ws || w->outputs_ws || (m->outputs_nl_ws && m->nws > 0)) {
        BG_ALLOC(w->ws, (size_t)m->nws, D);
        if (ok) for (i = 0; i < m->nws; ++i) w->ws[i] = NAN;   /* no key matches NaN: every site computes first */
    }
    w->gfast = ng > 0 && m->g_linear != NULL;
    for (i = 0; i < (int)ng && w->gfast; ++i) if (!m->g_linear[i]) w->gfast = 0;
    if (w->gfast) {
        BG_ALLOC(w->gl_off, ng * BG_MAX_MODES, sizeof(int)); BG_ALLOC(w->gl_cnt, ng * BG_MAX_MODES, sizeof(int));
        BG_ALLOC(w->gl_c0, ng * BG_MAX_MODES, D); BG_ALLOC(w->gl_row, ng, sizeof(int)); BG_ALLOC(w->gp, 5 * ng, D);
        BG_ALLOC(w->dev, nx, D); BG_ALLOC(w->xS, nx, D); BG_ALLOC(w->xN, nx, D);
        BG_ALLOC(w->gp_stamp, ng, sizeof(unsigned)); BG_ALLOC(w->cand_buf, ng, sizeof(int));
        BG_ALLOC(w->ga_k, ng, sizeof(int)); BG_ALLOC(w->ga_off, ng, sizeof(int)); BG_ALLOC(w->ga_cnt, ng, sizeof(int));
        BG_ALLOC(w->ga_c0a, ng, D);
        w->ga_ver = -1;
        if (ok) for (i = 0; i < (int)ng * BG_MAX_MODES; ++i) w->gl_off[i] = -1;
    }
    BG_ALLOC(w->cand_all, ng, sizeof(int));
    if (ok) for (i = 0; i < (int)ng; ++i) w->cand_all[i] = i;
    w->cand = w->cand_all;
    w->ncand = ng;
    w->gp_step = 1;                   /* the stamps start at 0: no polynomial is held */
#undef BG_ALLOC
    w->tS = NAN;
    if (ok) return 0;
    free_w(w);
    return fail(w, BG_ERR_ALLOC, "bg_integrate", w->o->t0, NULL, "out of memory");
}

/* The first DOPRI5 step when none is given (bg_options.h 0): Hairer's hinit (Hairer, Norsett &
   Wanner, dopri5), with the error norm's RMS and weights. From the scaled sizes of x0 and f0
   (scale atol + rtol |x0|) a first guess h = 0.01 |x0| / |f0| (BG_H0_FLOOR when either is
   ~0), one explicit Euler step to estimate the second derivative, and h = (0.01 / max(|f0|,
   |f'|))^(1/5), at most 100 times the guess, hmax and t1 - t0. One rhs call. */
static double initial_step(W *w)
{
    const bg_options *o = w->o;
    int i, n = w->nint, rc;
    double dnf = 0.0, dny = 0.0, der2 = 0.0, der12, h, h1, span = w->t1 - w->t;
    for (i = 0; i < n; ++i) {
        double sk = o->atol + o->rtol * fabs(w->x[i]);
        dnf += w->ew[i] * (w->f0[i] / sk) * (w->f0[i] / sk);
        dny += w->ew[i] * (w->x[i] / sk) * (w->x[i] / sk);
    }
    dnf /= (double)w->nctrl;
    dny /= (double)w->nctrl;
    h = (dnf <= 1e-10 || dny <= 1e-10) ? BG_H0_FLOOR : 0.01 * sqrt(dny / dnf);
    if (o->hmax > 0.0 && h > o->hmax) h = o->hmax;
    if (span > 0.0 && h > span) h = span;
    for (i = 0; i < n; ++i) w->xi[i] = w->x[i] + h * w->f0[i];
    if (n < w->nx) memcpy(w->xi + n, w->x + n, sizeof(double) * (size_t)(w->nx - n));
    rc = eval_f(w, w->t + h, w->xi, w->k[1]);
    if (rc != 0 || !finite_vec(w->k[1], n)) return h;   /* the first step's own checks report it */
    for (i = 0; i < n; ++i) {
        double sk = o->atol + o->rtol * fabs(w->x[i]), e = (w->k[1][i] - w->f0[i]) / sk;
        der2 += w->ew[i] * e * e;
    }
    der2 = sqrt(der2 / (double)w->nctrl) / h;
    der12 = fmax(der2, sqrt(dnf));
    h1 = der12 <= 1e-15 ? fmax(1e-6, h * 1e-3) : pow(0.01 / der12, 0.2);
    h = fmin(100.0 * h, h1);
    if (o->hmax > 0.0 && h > o->hmax) h = o->hmax;
    if (span > 0.0 && h > span) h = span;
    return h;
}

/* The initial state of a run: the record's integrals, x0 and the modes, the error norm's
   weights, the peaks and outputs at t0, the first rate, guards and step. */
static int run_setup(W *w, const double *x0, const double *d0)
{
    const bg_model *m = w->m;
    const bg_options *o = w->o;
    const bg_input *in = w->in;
    bg_result *r = w->r;
    int i, rc, nx = w->nx, ng = w->ng, ns = m->nsup;
    /* RK4: sample the peaks of nonlinear outputs about every BG_RK4_PEAK_DT s (the parabola
       through the last three samples refines them) */
    w->peak_stride = (o->method == BG_RK4 && o->h > 0.0) ? (long)floor(BG_RK4_PEAK_DT / o->h + 0.5) : 1;
    if (w->peak_stride < 1) w->peak_stride = 1;
    /* the error norm's states: all (energy_err 1), or all but the energy quadratures (0 and 2) */
    for (i = 0; i < nx; ++i) {
        w->ew[i] = (o->energy_err != 1 && m->x_energy && m->x_energy[i]) ? 0.0 : 1.0;
        if (w->ew[i] > 0.0) w->nctrl++;
    }
    if (w->nctrl == 0) { for (i = 0; i < nx; ++i) w->ew[i] = 1.0; w->nctrl = nx; }
    w->nint = nx;
    if (o->energy_err == 0 && m->x_energy)
        while (w->nint > 1 && m->x_energy[w->nint - 1]) w->nint--;
    for (i = 0; i < w->nint; ++i) if (w->ew[i] > 0.0) w->ectl[w->nectl++] = i;
    /* the stage states of the trailing energy quadratures are never read (a rate reads no energy
       state: test_energy_states_are_read_by_no_rate), so the stage loops stop before them; the
       default run's DOPRI5 stage loops over 26 of its 41 states (issue 26) */
    w->nstg = w->nint;
    if (m->x_energy)
        while (w->nstg > 1 && m->x_energy[w->nstg - 1]) w->nstg--;
    w->nerr = w->nectl < w->nint ? (w->nectl > 0 ? w->ectl[w->nectl - 1] + 1 : 0) : w->nint;
    /* exact integrals of the piecewise-linear accelerations at the samples */
    for (i = 0; i < ns; ++i) {
        long j;
        for (j = 1; j < in->nsamp; ++j) {
            double a0 = in->acc[(j - 1) * ns + i], a1 = in->acc[j * ns + i], dt = in->dt;
            double v0 = w->vcum[(j - 1) * ns + i];
            w->vcum[j * ns + i] = v0 + 0.5 * dt * (a0 + a1);
            w->dcum[j * ns + i] = w->dcum[(j - 1) * ns + i] + v0 * dt + dt * dt * (2.0 * a0 + a1) / 6.0;
        }
    }
    memcpy(w->x, x0, sizeof(double) * (size_t)nx);
    memcpy(w->x1, x0, sizeof(double) * (size_t)nx);   /* the states past nint keep these values, */
    memcpy(w->xprev, x0, sizeof(double) * (size_t)nx);   /* in every buffer x, x1 and xprev rotate through */
    memcpy(w->xe, x0, sizeof(double) * (size_t)nx);
    w->t = o->t0;
    if (d0) memcpy(w->d, d0, sizeof(double) * (size_t)m->nd);
    else if (m->nd > 0) {
        input_at(w, w->t);
        if (m->init_modes(w->t, w->x, w->d, w->p, w->u) < 0)
            return fail(w, BG_ERR_RHS, "init_modes", w->t, w->x, "init_modes failed");
    }
    if ((rc = peaks_setup(w)) != 0) return rc;
    input_at(w, w->t);   /* every output finite at the start (a linear one is not evaluated again) */
    if ((rc = eval_y(w, w->t, w->x, w->y)) != 0) return out_fail(w, rc, w->t, w->x, w->y);
    if (r->ev_count) memset(r->ev_count, 0, sizeof(long) * (size_t)(ng * BG_MAX_MODES));
    rc = eval_f(w, w->t, w->x, w->f0);
    if (rc != 0 || !finite_vec(w->f0, nx))
        return fail(w, rc < 0 ? BG_ERR_RHS : BG_ERR_NONFINITE, "rhs", w->t, w->x, "right-hand side failed at the initial state");
    eval_g(w, w->t, w->x, w->g0);
    for (i = 0; i < ng; ++i) w->armed[i] = (unsigned char)(w->g0[i] > 0.0);
    lin_restart(w, w->t, w->x, w->f0);
    if ((rc = peaks_at(w, w->t, w->x)) != 0) return rc;
    w->h = 1.0;
    if ((rc = sample_outputs(w, w->t, 0)) != 0) return rc;
    w->hnat = o->method == BG_RK4 || o->h > 0.0 ? o->h : initial_step(w);
    if (o->hmax > 0.0 && w->hnat > o->hmax) w->hnat = o->hmax;
    return 0;
}

/* The bounds of the next step (stop flag, clock, step budget) and its size: RK4 to the next grid
   point, DOPRI5 the step the control proposes, clipped at the next record sample and t1.
   Returns 0 with *h and *clipped, 1 when no step is to be taken (a grid point already reached),
   or a failure code. */
static int step_begin(W *w, double *h, int *clipped)
{
    const bg_options *o = w->o;
    bg_result *r = w->r;
    /* the stop flag at every step, the clock by the model calls of the steps since the last poll */
    if (halted(w, r->rhs_calls - w->rhs_seen)) return stop_run(w);
    w->rhs_seen = r->rhs_calls;
    if (r->steps + r->rejected >= w->budget) {
        char msg[200];
        snprintf(msg, sizeof msg, "step budget of %ld steps exhausted at t = %.9g s (%ld accepted, %ld rejected; "
                 "mean step %.3g s)", w->budget, w->t, r->steps, r->rejected,
                 r->steps > 0 ? (w->t - o->t0) / (double)r->steps : 0.0);
        return fail(w, BG_ERR_MAXSTEPS, "bg_integrate", w->t, w->x, msg);
    }
    *clipped = 0;
    if (o->method == BG_RK4) {
        double tg = o->t0 + (double)(w->ngrid + 1) * o->h;
        if (tg > w->t1) tg = w->t1;
        *h = tg - w->t;
        if (*h <= BG_RK4_GRID_SNAP * o->h) { w->ngrid++; return 1; }
    } else {
        double stop = next_stop(w, w->t);
        *h = w->hnat;
        if (o->hmax > 0.0 && *h > o->hmax) *h = o->hmax;
        if (w->t + *h > stop) { *h = stop - w->t; *clipped = 1; }
        if (w->t + *h > w->t1) { *h = w->t1 - w->t; *clipped = 1; }
    }
    r->h_last = *h;
    return 0;
}

/* A rejected DOPRI5 step of size h (error norm err, or a non-finite stage, state or error):
   the next try, or BG_ERR_STEPSIZE / BG_ERR_NONFINITE when it would fall below the floor. */
static int step_reject(W *w, double h, double err, int nonfinite)
{
    const bg_options *o = w->o;
    w->r->rejected++;
    if (nonfinite) w->hnat = BG_FAC_NONFINITE * h;
    else w->hnat = h * fmax(BG_FAC_MIN, BG_SAFETY * pow(err, -0.2));
    if (w->hnat < o->hmin || w->hnat < BG_HMIN_ULPS * DBL_EPSILON * fabs(w->t)) {
        char msg[200];
        snprintf(msg, sizeof msg, "step size collapsed to %.3g s (minimum %.3g s) at t = %.17g s", w->hnat,
                 fmax(o->hmin, BG_HMIN_ULPS * DBL_EPSILON * fabs(w->t)), w->t);
        return fail(w, nonfinite ? BG_ERR_NONFINITE : BG_ERR_STEPSIZE, "rhs", w->t, w->x, msg);
    }
    return 1;
}

/* The method's step of size h from (w->t, w->x) into (w->x1, w->f1) (DOPRI5: its error norm in
   *err). Returns 0 for a step to accept, 1 for a rejected DOPRI5 step (the next size set), or a
   failure code (RK4: any non-finite value stops the run). */
static int step_attempt(W *w, double h, double *err)
{
    /* the states a step moves and checks: the trailing energy states past nint keep their initial
       values when energy is not tracked, their rates not checked (checking them was a quarter of the
       check's work; nothing reads them) */
    int rc, nx = w->nint, nonfinite;
    if (w->o->method == BG_RK4) {
        rc = rk4_step(w, h, w->x1);
        if (rc == 0) rc = eval_f(w, w->t + h, w->x1, w->f1);
        if (rc != 0) {
            /* a recoverable code at a fixed step is a non-finite value: the state blew up */
            return fail(w, rc > 0 ? BG_ERR_NONFINITE : BG_ERR_RHS, "rhs", w->t, w->x,
                        rc > 0 ? "right-hand side reported a non-finite value at a fixed RK4 step"
                               : "right-hand side failed");
        }
        if (finite_vec2(w->x1, w->f1, nx)) return 0;
        if (!finite_vec(w->x1, nx))
            return fail(w, BG_ERR_NONFINITE, "rhs", w->t, w->x, "non-finite state after an RK4 step");
        return fail(w, BG_ERR_NONFINITE, "rhs", w->t, w->x,
                    "right-hand side reported a non-finite value at a fixed RK4 step");
    }
    rc = dopri5_step(w, h, w->x1, w->f1, err);
    if (rc < 0) return fail(w, BG_ERR_RHS, "rhs", w->t, w->x, "right-hand side failed");
    /* a non-finite stage, state or error estimate: shrink by a fixed factor (a non-finite
       state can come with a finite, even small, error norm, which must not grow the step) */
    nonfinite = rc > 0 || !isfinite(*err) || !finite_vec2(w->x1, w->f1, nx);
    if (nonfinite || !(*err <= 1.0)) return step_reject(w, h, *err, nonfinite);
    return 0;
}

/* The peaks over an accepted step without event: the linear outputs by their Hermite, the
   others at the scan points and the step end (RK4: every peak_stride steps, and the last). */
static int peaks_step(W *w, double h)
{
    const bg_options *o = w->o;
    lin_step(w, w->t, h, w->x1, w->f1);
    if (w->nnl > 0 &&
        !(o->method == BG_RK4 && w->nscan == 0 && ++w->since_peak < w->peak_stride && w->t + h < w->t1 - BG_RK4_END_REL * h)) {
        w->since_peak = 0;
        return peaks_dense(w, 1.0);
    }
    return 0;
}

/* An accepted step of size h without event (error norm err; clipped: cut at a record sample or
   t1): outputs and peaks, the step taken, and the next step size. */
static int step_accept(W *w, double h, double err, int clipped)
{
    int rc;
    w->loc_unc = 0.0;           /* time moves on without an event */
    if ((rc = sample_outputs(w, w->t + h, 1)) != 0) return rc;
    if ((rc = peaks_step(w, h)) != 0) return rc;
    {
        /* with sampled peaks this step's interpolant becomes the previous step's, by rotating
           buffers (x1 takes the old previous start, which the next step overwrites): its start
           state and DOPRI5's dense coefficients, or RK4's start rate (f1 takes the old fprev) */
        int q, rk4 = w->o->method == BG_RK4, keep = w->nnl > 0 && (rk4 || w->dense_ready);
        double *s;
        if (keep) { s = w->xprev; w->xprev = w->x; w->x = w->x1; w->x1 = s; w->t_prev = w->t; w->h_prev = h; }
        else { s = w->x; w->x = w->x1; w->x1 = s; }
        if (keep && rk4) { s = w->fprev; w->fprev = w->f0; w->f0 = w->f1; w->f1 = s; }
        else { s = w->f0; w->f0 = w->f1; w->f1 = s; }
        for (q = 1; q < 5 && keep && !rk4; ++q) { s = w->rrp[q]; w->rrp[q] = w->rr[q]; w->rr[q] = s; }
        w->prev_ok = keep;
        w->t += h;
        s = w->g0; w->g0 = w->g1; w->g1 = s;
    }
    /* the armed flags of the step end: find_event's, which already arm every guard positive at the
       step end (its last sample; a quiet step: every guard armed and positive), by swapping the
       buffers (find_event writes every loc_armed flag before it reads one) */
    { unsigned char *sa = w->armed; w->armed = w->loc_armed; w->loc_armed = sa; }
    w->r->steps++;
    w->cascade = 0;
    if (w->o->method == BG_RK4) w->ngrid++;
    else {
        double fac = err > 0.0 ? BG_SAFETY * pow(err, -0.2) : BG_FAC_MAX;
        if (fac > BG_FAC_MAX) fac = BG_FAC_MAX;
        if (fac < BG_FAC_MIN) fac = BG_FAC_MIN;
        if (clipped) { if (fac * h > w->hnat) w->hnat = fac * h; }
        else w->hnat = fac * h;
    }
    return 0;
}

/* The event of guard *kk found by the scan at theta th (bracket from th_lo) located on the step
   map: refine(), then, while the step map puts another guard's crossing first (one armed and
   positive at the step start that is already negative at the located state, by more than
   10 event_tol at its rate: a friction bearing's band edge passed 45 us before the event of
   another bearing, its band force 1.3e-4 above mu N), that one instead. Leaves the event time
   from w->t in *tau and the state there in w->xe. */
static int locate_event(W *w, int *kk, double th, double th_lo, double *tau)
{
    int again, rc, ng = w->ng;
    double h = w->h;
    rc = refine(w, *kk, th, th_lo, tau);
    for (again = 0; rc == 0 && again < BG_RETARGET_MAX; ++again) {
        int q, k2 = -1;
        double past = 10.0 * w->o->event_tol;
        eval_g(w, w->t + *tau, w->xe, w->gi);
        for (q = 0; q < ng; ++q) {
            double a, b, dg;
            if (q == *kk || !w->armed[q] || !(w->g0[q] > 0.0) || !(w->gi[q] < 0.0)) continue;
            a = *tau / h - BG_NEWTON_FD;
            b = *tau / h + BG_NEWTON_FD;
            if (a < 0.0) a = 0.0;
            if (b > 1.0) b = 1.0;
            dg = (guard_at(w, b, q) - guard_at(w, a, q)) / ((b - a) * h);
            if (dg < 0.0 && w->gi[q] / dg > past) { past = w->gi[q] / dg; k2 = q; }
        }
        if (k2 < 0) break;
        *kk = k2;
        rc = refine(w, *kk, *tau / h, 0.0, tau);
    }
    if (rc != 0) return fail(w, BG_ERR_RHS, "rhs", w->t, w->x, "right-hand side failed during event location");
    if (!finite_vec(w->xe, w->nx)) return fail(w, BG_ERR_NONFINITE, "rhs", w->t, w->x, "non-finite state at an event");
    return 0;
}

/* The part of the step up to the located event (tau from w->t, the state in w->xe; th the scan's
   theta): outputs and peaks in the old modes, then the step taken. */
static int to_event(W *w, double th, double tau)
{
    int rc, redo = 0;
    double h_step = w->h;
    const bg_options *o = w->o;
    if (o->method == BG_DOPRI5 && tau > 0.0 &&
        (w->nnl > 0 || w->nlin > 0 || (o->out_dt > 0.0 && w->r->nsel > 0))) {
        /* the redo step's own dense output (its stages are the location's last step to tau): the
           samples and peaks up to the event lie on the solution that reaches the event state.
           The attempted step's interpolant differs from it by the dense output's error: a friction
           band force sampled 0.98 us before its band->slip event read 147.170 kN for mu N =
           147.15 (red team), the interpolant past the band edge the step map had not reached */
        if ((rc = eval_f(w, w->t + tau, w->xe, w->k[6])) != 0)
            return fail(w, BG_ERR_RHS, "rhs", w->t, w->x, "right-hand side failed during event location");
        dense_coeffs(w->nint, tau, w->x, w->xe, w->f0, w->k[6], w->k[2], w->k[3], w->k[4], w->k[5], w->rr[1],
                     w->rr[2], w->rr[3], w->rr[4]);
        w->dense_ready = 1;
        w->h = tau;
        th = 1.0;
        redo = 1;
    }
    if ((rc = sample_outputs(w, w->t + tau, 1)) != 0) return rc;
    if ((rc = peaks_dense(w, th * (1.0 - BG_EVENT_PEAK_REL))) != 0) return rc;
    /* the event state, old modes; a vertex between it and the samples before lies on the
       interpolant up to the event (the redo step's, or the attempted step's, formed before the
       location overwrote the stages) */
    w->vtx_ok = 1;
    w->vtx_hi = w->h > 0.0 ? tau / w->h : 0.0;
    w->seg_end = 1;
    rc = peaks_at(w, w->t + tau, w->xe);
    w->seg_end = 0;
    w->vtx_ok = 0;
    if (rc != 0) return rc;
    if (w->nlin > 0) {
        /* the rate at the event state, old modes (DOPRI5: the last stage of the redo step, evaluated
           once here, not at every trial step of the location) */
        if (!redo && (rc = eval_f(w, w->t + tau, w->xe, w->k[6])) != 0)
            return fail(w, BG_ERR_RHS, "rhs", w->t, w->x, "right-hand side failed during event location");
        lin_step(w, w->t, tau, w->xe, w->k[6]);
    }
    w->h = h_step;
    /* an event step too short to advance t (tau below half an ulp of t) belongs to the
       same instant: the cascade count goes on, so modes that switch back and forth
       without time advancing stop after max_cascade events, not the step budget */
    if (w->t + tau != w->t) w->cascade = 0;
    w->t += tau;
    memcpy(w->x, w->xe, sizeof(double) * (size_t)w->nx);
    w->r->steps++;
    memcpy(w->armed, w->loc_armed, (size_t)w->ng);
    return 0;
}

/* The jump of guard kk at (w->t, w->x), every event it sets off at the same instant (cascades and
   breakaways), and the restart in the new modes: its rate, peaks and the RK4 grid. */
static int restart(W *w, int kk)
{
    int i, kb, rc;
    if ((rc = process_events(w, kk, &w->cascade)) != 0) return rc;
    w->nhist = 0;       /* outputs may jump with the mode: no parabola across the event */
    w->prev_ok = 0;     /* nor an interpolant of the old modes */
    w->tS = NAN;        /* nor for the guards (dip()) */
    w->gS_lazy = 0;
    for (;;) {
        rc = eval_f(w, w->t, w->x, w->f0);
        if (rc != 0 || !finite_vec(w->f0, w->nx))
            return fail(w, rc < 0 ? BG_ERR_RHS : BG_ERR_NONFINITE, "rhs", w->t, w->x, "right-hand side failed after a jump");
        /* a guard that is really negative at the restart fires at once (same instant) */
        if ((kb = breakaway(w)) < 0) break;
        if ((rc = process_events(w, kb, &w->cascade)) != 0) return rc;
    }
    {
        /* the restart state in its new modes, unless a disarmed guard is really negative there:
           then some element's new mode does not hold yet (a bearing stuck where the force needed
           exceeds mu_s N, which slips at the next scan) and its output at this state is not a
           response (415 kN recorded for a capacity of 147 kN); the event state itself was
           taken in the old modes (to_event), and the settled state is taken at the next restart.
           A guard below 0 by no more than its rate times breakaway's dt lies on its surface (the
           new mode's own guard, -5e-20 after a backfill's switch to passive): that state holds,
           and its outputs are the response (skipping it lost the backfill damping force's jump at
           the switch, its peak: 825.11 kN reported at rtol 1e-10 against 826.14 in the record) */
        int settled = 1;
        double sdt = sign_dt(w);
        for (i = 0; i < w->ng; ++i)
            if (!w->armed[i] && w->g0[i] < 0.0 && !(w->g_rate_ok && -w->g0[i] <= fabs(w->gA[i]) * sdt)) {
                settled = 0;
                break;
            }
        if (settled && (rc = peaks_at(w, w->t, w->x)) != 0) return rc;
    }
    lin_restart(w, w->t, w->x, w->f0);
    if (w->o->method == BG_RK4) {
        double tg = w->o->t0 + (double)(w->ngrid + 1) * w->o->h;
        if (tg - w->t <= BG_RK4_GRID_SNAP * w->o->h) w->ngrid++;
    }
    return 0;
}

/* An event of guard kk inside the attempted step (scan theta th, bracket from th_lo): the step
   is redone exactly to the event time (none when th is 0: at the restart), then the restart. */
static int event_step(W *w, int kk, double th, double th_lo)
{
    int rc;
    if (!w->dense_ready) prepare_dense(w);     /* before refine() overwrites the stages */
    if (w->gfast && w->gp_ready == 0) gpoly_prepare(w);
    if (th > 0.0) {
        double tau = 0.0;
        if ((rc = locate_event(w, &kk, th, th_lo, &tau)) != 0) return rc;
        if ((rc = to_event(w, th, tau)) != 0) return rc;
    }
    return restart(w, kk);
}

/* One step of the run: 0 to go on (a step taken, rejected or skipped), else a failure code. */
static int one_step(W *w)
{
    double h = 0.0, err = 0.0, th = 0.0, th_lo = 0.0;
    int clipped = 0, kk = -1, ev, rc;
    if ((rc = step_begin(w, &h, &clipped)) != 0) return rc > 0 ? 0 : rc;
    if ((rc = step_attempt(w, h, &err)) != 0) return rc > 0 ? 0 : rc;
    w->h = h;
    w->dense_ready = 0;      /* the dense output and the guard polynomials are prepared on first use */
    w->gp_ready = 0;
    w->gp_step++;
    eval_g(w, w->t + h, w->x1, w->g1);
    ev = find_event(w, &kk, &th, &th_lo);
    if (ev < 0) return stop_run(w);
    if (!ev) return step_accept(w, h, err, clipped);
    return event_step(w, kk, th, th_lo);
}

/* The final time, state, modes and outputs of a run that ended with code rc. */
static int finish(W *w, int rc)
{
    const bg_model *m = w->m;
    bg_result *r = w->r;
    lin_flush(w);
    r->t_final = w->t;
    if (r->x_final) memcpy(r->x_final, w->x, sizeof(double) * (size_t)w->nx);
    if (r->d_final && m->nd > 0) memcpy(r->d_final, w->d, sizeof(double) * (size_t)m->nd);
    if (r->y_final && m->ny > 0) {
        /* the outputs at the final state with the input at the final time (support motions of a
           multi-support run included); a failure here is reported only on an otherwise good run */
        int yrc;
        input_at(w, w->t);
        yrc = eval_y(w, w->t, w->x, r->y_final);
        if (yrc != 0 && rc == 0) rc = out_fail(w, yrc, w->t, w->x, r->y_final);
    }
    if (rc == 0) r->status = BG_OK;
    return rc;
}

int bg_integrate(const bg_model *m, const bg_options *o, const bg_input *in, const double *p,
                 const double *x0, const double *d0, bg_result *r)
{
    W w;
    int rc;
    memset(&w, 0, sizeof w);
    w.m = m; w.o = o; w.in = in; w.p = p; w.r = r;
    w.rhs = (o->energy_err == 0 && m->rhs_dynamic) ? m->rhs_dynamic : m->rhs;
    if (m->nws > 0) {
        w.rhs_ws = (o->energy_err == 0 && m->rhs_dynamic) ? m->rhs_dynamic_ws : m->rhs_ws;
        w.outputs_ws = m->outputs_ws;
    }
    w.nx = m->nx; w.nd = m->nd; w.ng = m->ng; w.ny = m->ny; w.nu = m->nu; w.nsup = m->nsup;
    w.seg_keep = m->nsup >= 1 && m->nsup <= BG_SEG_MAX;
    w.nscan = o->n_scan < 0 ? 0 : o->n_scan;
    w.t1 = o->t1;
    r->n_out = r->n_events = r->steps = r->rejected = r->rhs_calls = 0;
    r->status = 0; r->fail_t = 0.0; r->fail_fn[0] = '\0'; r->message[0] = '\0';
    r->max_steps = 0; r->h_last = 0.0;
    if ((rc = check_args(&w, x0)) != 0) return rc;
    if ((rc = alloc_w(&w)) != 0) return rc;
    if ((rc = run_setup(&w, x0, d0)) != 0) { lin_flush(&w); free_w(&w); return rc; }
    while (w.t < w.t1 - BG_T_END_REL * (fabs(w.t1) + 1.0))
        if ((rc = one_step(&w)) != 0) break;
    rc = finish(&w, rc);
    free_w(&w);
    return rc;
}
