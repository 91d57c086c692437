/* bg_integrator.h - the shared event integrator of bridgegen (C99).
 *
 * One integrator for every generated model, driven through a table of function pointers
 * (bg_model). Methods: fixed-step classical RK4 (the reference paper's method) and adaptive
 * Dormand-Prince 5(4) with dense output. Guards are scanned at the step end and at interior
 * points of the step's interpolant; a guard that stays positive at three consecutive samples
 * (scan points and step ends, across accepted steps) but whose parabola through them dips
 * below 0 is looked for at the vertex on the interpolant (a brief excursion inside one scan
 * interval). Crossings are located by Illinois on the interpolant and refined by Newton on the
 * step map itself (kept in the scan bracket; widened to the step start when the step map is
 * already negative at the bracket's left end; when another guard, armed and positive at the
 * step start, is negative at the located state by more than 10 event_tol at its rate, that one
 * is located instead, up to 3 times), then the step is redone exactly to the event time, the
 * jump applied and the method restarted.
 *
 * Event semantics: a guard fires when it falls to <= 0 after having been > 0 since the last
 * restart ("armed"). A guard that is <= 0 at a restart (a root of its own jump, or a grazing
 * contact) is disarmed; if it is negative at the first scan point of the next step it fires
 * at the restart time itself (one that stays exactly 0 does not fire), unless it first rises
 * into the new mode: rate > 0 at the restart and positive at one of the probes th1 2^-i
 * (i = 1..BG_GRAZE_PROBES, th1 the first scan point), a grazing of its switching surface; it
 * is then armed and its crossing located in the step. A disarmed guard that is negative at a
 * restart by more than the restart's uncertainty is a real sign and fires at once, whatever
 * its sign at the first scan point: rising, and below both -(its rate x max(1 ns, 10 event_tol))
 * (the time to which events are located) and -64 rounding units of its terms (a value set to 0
 * by the jump itself); a falling or flat one is left to the first-scan-point rule. Events at one
 * instant, including event steps too short to advance t (below half an ulp of t), count towards
 * max_cascade.
 *
 * Peaks: of every output, or of the outputs listed in bg_result.peak_sel. An output flagged
 * linear by the model (bg_model.y_linear: affine in x, coefficients independent of t, d and u)
 * has its rate dy/dt = C xdot from the step-end derivatives the method has anyway: its extrema
 * are located by a cubic Hermite on (y, dy/dt) across every accepted step (and the part of a
 * step up to an event), no output evaluation inside a step. The coefficients C are read once per
 * run by probing the outputs function at x = 0 and at the unit vectors. Any other output (forces
 * of nonlinear laws, energies) is sampled at the step ends and interior scan points (RK4: about
 * every BG_RK4_PEAK_DT s, and at events), each interior extremum refined by the vertex of the
 * parabola through the last three samples; these samples call bg_model.outputs_nl_ws (version 6:
 * the model's outputs that are not flagged linear only, the same values) when the model has it.
 *
 * Interior guard scans: when every guard is flagged linear (bg_model.g_linear: affine in x in
 * each mode, coefficients independent of t, u and the other modes), each guard's row C_k in the
 * current mode is read once per (guard, mode value) by probing the guards function, and on each
 * step the guards are quartics in theta whose coefficients are C_k times the dense-output
 * coefficients: the interior scan points and the Illinois iterations evaluate these scalars
 * instead of rebuilding the state and calling the guards. Lazily (DOPRI5): when every guard is
 * armed, positive at the step end and above 0 on the whole step by a bound (min of its step-end
 * values less |C_k| times each state's bound of the dense output's distance from its chord), the
 * step is not scanned at all and no polynomial is formed; the guards at its last scan point (the
 * earlier sample of the next step's first interval) are read from the interpolated state there
 * when the next step is scanned.
 *
 * Energy states (bg_model.x_energy: quadratures that feed back into nothing) enter the DOPRI5
 * error norm only when bg_options.energy_err is 1; with 2 (the default) they are integrated but do
 * not steer the step (the norm is the RMS over the other states: the steps, events and response
 * are those of a run without them, bit for bit), and with 0, when the model has a bg_model.rhs_dynamic
 * (version 4), they are not integrated: that rhs computes the other rates as rhs does and sets
 * the energy rates to 0, so the energy states keep their initial values (without it they are
 * integrated, those after the last other state excepted).
 *
 * Non-finite values: the generated rhs and outputs return 1 when a value they wrote is not
 * finite (0 otherwise); the integrator also checks the new state and its derivative once per
 * step (DOPRI5: an rhs code > 0, a non-finite stage, state or error norm rejects the step with
 * the factor BG_FAC_NONFINITE; RK4: stops with BG_ERR_NONFINITE). An outputs code > 0 (at the
 * start, a scan point, a sample or the end) stops the run with BG_ERR_NONFINITE, fail_fn
 * "outputs" and the message "non-finite output <index> at t = <t> s".
 *
 * Units are those of the model (kN, m, s, t). Return codes follow SUNDIALS CVODE: model
 * functions return 0 (ok), > 0 (recoverable: the adaptive method retries a smaller step),
 * < 0 (fatal). bg_integrate returns BG_OK or one of the BG_ERR_* codes and fills
 * bg_result.status, .fail_t, .fail_x, .fail_fn and .message on failure.
 *
 * Bounded runs: every integration has a step budget (attempted steps, accepted + rejected):
 * bg_options.max_steps when > 0, else ceil((t1 - t0) / h_floor) + BG_STEP_BUDGET_MARGIN
 * for DOPRI5 (h_floor 0: BG_H_FLOOR) and BG_RK4_BUDGET_FACTOR * ceil((t1 - t0) / h) +
 * BG_STEP_BUDGET_MARGIN for RK4 (room for one event step per grid step), never more than
 * BG_MAX_STEPS_CAP. DOPRI5 stops when the step it would retry falls below
 * max(hmin, BG_HMIN_ULPS * DBL_EPSILON * |t|) (BG_ERR_STEPSIZE). The clock and the stop flag
 * are checked by the work done, not by the steps, so that a step made expensive by its options
 * (a large n_scan, a small out_dt) does not delay them: the stop flag at every step and every
 * scan point and sampled output inside a step; with max_wall > 0 a monotonic clock is read
 * whenever BG_WALL_CHECK_WORK model calls (rhs, guards at a scan point, outputs) have been made
 * since the last read, and the run stops past max_wall seconds (BG_ERR_WALLTIME), within that
 * much work (plus at most one event location: bounded iterations) of the limit. bg_request_stop()
 * (async-signal-safe: it only sets a volatile sig_atomic_t) makes the running bg_integrate, in
 * any thread of the process, return BG_ERR_INTERRUPTED at its next step or scan point (the step
 * in progress is dropped); the flag stays set (and later calls return at once)
 * until bg_clear_stop(). A caller that wants Ctrl-C to stop a run calls bg_clear_stop(),
 * then arranges for SIGINT to call bg_request_stop() while bg_integrate runs. Every stop
 * fills fail_t (s) and fail_x with the last accepted time and state.
 */
#ifndef BG_INTEGRATOR_H
#define BG_INTEGRATOR_H

#ifdef __cplusplus
extern "C" {
#endif

#define BG_INTEGRATOR_VERSION 6
#define BG_MAX_MODES 8

/* The integrator's defaults: this table is their one home. bg_default_options() sets them,
 * the generated main.c uses them, and the Python binding (generator/runtime/__init__.py) reads
 * these numeric BG_ lines from this file for its Options, so a change here changes every
 * caller. */
#define BG_DEFAULT_RTOL 1e-6            /* DOPRI5 relative tolerance */
#define BG_DEFAULT_ATOL_PER_RTOL 1e-2   /* atol = this x rtol (m, rad, m/s...: a 1 cm scale) */
#define BG_DEFAULT_RK4_DT 2e-5          /* s: the RK4 step (the reference paper's) */
#define BG_DEFAULT_HMIN 1e-12           /* s: the smallest step DOPRI5 may retry */
#define BG_DEFAULT_N_SCAN 2             /* interior scan points per DOPRI5 step (RK4: 0) */
#define BG_DEFAULT_MAX_CASCADE 64       /* events allowed at one instant */
#define BG_DEFAULT_EVENT_TOL 1e-13      /* s: time tolerance of event location */

/* bounds of a run (see the header comment) */
#define BG_H_FLOOR 1e-6                 /* s: floor on the mean DOPRI5 step behind the default budget
                                           (1/20 of the reference RK4 step 2e-5 s) */
#define BG_RK4_BUDGET_FACTOR 2.0        /* RK4 budget per grid step (one event step each) */
#define BG_STEP_BUDGET_MARGIN 100000.0  /* steps added to every default budget */
#define BG_MAX_STEPS_CAP 1e9            /* the default budget never exceeds this many steps */
#define BG_HMIN_ULPS 8.0                /* relative floor of the DOPRI5 step, in units of eps |t| */
#define BG_WALL_CHECK_WORK 1024         /* model calls between two reads of the clock (max_wall) */
#define BG_RK4_PEAK_DT 1e-4             /* s: RK4 samples the peaks of nonlinear outputs about this often */

typedef int (*bg_rhs_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                         double *xdot);
typedef int (*bg_rhs_ws_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                            double *xdot, double *ws);
typedef int (*bg_guards_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                            double *g);
typedef int (*bg_jump_fn)(int k, double t, double *x, double *d, const double *p, const double *u);
typedef int (*bg_init_modes_fn)(double t, const double *x, double *d, const double *p, const double *u);
typedef int (*bg_outputs_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                             double *y);
typedef int (*bg_outputs_ws_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                                double *y, double *ws);

typedef struct bg_model {
    int nx, nd, np, nu, ng, ny;
    int nsup;                 /* number of supports (ground-motion records) */
    int multi;                /* 0: u = [a_g]; 1: u = [a_s (nsup), v_s (nsup), u_s (nsup)] */
    const int *guard_mode;    /* ng entries: index into d of the guard's mode variable */
    bg_rhs_fn rhs;
    bg_guards_fn guards;
    bg_jump_fn jump;
    bg_init_modes_fn init_modes;
    bg_outputs_fn outputs;
    /* appended in version 3 (NULL: none) */
    const unsigned char *y_linear;   /* ny flags: 1 output affine in x, coefficients independent of t, d, u;
                                        2 (multi-support) affine in x and the support displacements */
    const unsigned char *x_energy;   /* nx flags: energy quadrature states (feed back into nothing) */
    const unsigned char *g_linear;   /* ng flags: guard affine in x in each mode, coefficients of p only */
    /* appended in version 4 (NULL: none) */
    bg_rhs_fn rhs_dynamic;           /* the rhs with the energy rates set to 0 and not computed: used
                                        instead of rhs when bg_options.energy_err is 0 */
    /* appended in version 5 (NULL, 0: none) */
    bg_rhs_ws_fn rhs_ws;             /* internal: rhs, rhs_dynamic and outputs with a per-run workspace of */
    bg_rhs_ws_fn rhs_dynamic_ws;     /*   nws doubles, NaN at the start of a run, in which they memoise the */
    bg_outputs_ws_fn outputs_ws;     /*   libm calls of an element history state (a backfill's K(xm)): the */
    int nws;                         /*   same values bit for bit */
    /* appended in version 6 (NULL: none) */
    bg_outputs_ws_fn outputs_nl_ws;  /* internal: outputs_ws writing only the outputs with y_linear 0 (the
                                        same values bit for bit; the other slots untouched), called where
                                        only those are read (peaks inside a step); the workspace that of
                                        outputs_ws: with outputs_ws set it is used only when nws > 0 */
} bg_model;

enum { BG_RK4 = 0, BG_DOPRI5 = 1 };

enum {
    BG_OK = 0,
    BG_ERR_RHS = -1,        /* a model function returned a fatal code */
    BG_ERR_NONFINITE = -2,  /* non-finite state */
    BG_ERR_STEPSIZE = -3,   /* adaptive step size fell below hmin */
    BG_ERR_CASCADE = -4,    /* more than max_cascade events at one instant */
    BG_ERR_MAXSTEPS = -5,   /* max_steps exceeded */
    BG_ERR_JUMP = -6,       /* a jump function failed */
    BG_ERR_ALLOC = -7,      /* out of memory */
    BG_ERR_ARGS = -8,       /* inconsistent arguments */
    BG_ERR_INTERRUPTED = -9,/* bg_request_stop() was called */
    BG_ERR_WALLTIME = -10   /* the wall-clock limit max_wall was exceeded */
};

typedef struct bg_options {
    int method;          /* BG_RK4 or BG_DOPRI5 */
    double t0, t1;       /* s */
    double h;            /* RK4 step; DOPRI5 initial step (0: automatic, Hairer's hinit) (s) */
    double rtol, atol;   /* DOPRI5 tolerances */
    double hmax, hmin;   /* DOPRI5 step bounds (s); hmax 0: none */
    int n_scan;          /* interior scan points per step (guards and peaks) */
    int max_cascade;     /* events allowed at one instant */
    long max_steps;      /* step budget (attempted steps); 0: the default budget; < 0: refused */
    double out_dt;       /* interval of sampled outputs (s); 0: none */
    double event_tol;    /* time tolerance of event location (s) */
    double max_wall;     /* wall-clock limit (s); 0: none */
    double h_floor;      /* floor on the mean DOPRI5 step behind the default budget (s); 0: BG_H_FLOOR */
    /* appended in version 3 */
    int energy_err;      /* 2 (default): energy states integrated, not in the DOPRI5 error norm
                            (CVODES's default for quadratures): the steps are those of 0; 1: they
                            enter it too; 0: neither in it nor integrated */
} bg_options;

typedef struct bg_input {
    long nsamp;          /* samples per support */
    double dt;           /* sampling interval (s) */
    double t0;           /* time of the first sample (s) */
    const double *acc;   /* nsamp x nsup, row-major (m/s^2); linear between samples, 0 after */
} bg_input;

typedef struct bg_result {
    /* buffers provided by the caller */
    int nsel; const int *sel;            /* outputs to sample */
    long out_cap; double *out_t; double *out_y;   /* out_cap rows of nsel */
    double *peak_max, *peak_min, *t_max, *t_min;  /* ny each */
    long ev_cap; double *ev_t; int *ev_guard; int *ev_mode_before; int *ev_mode_after;
    long *ev_count;                       /* ng * BG_MAX_MODES: counts by (guard, mode before) */
    double *x_final, *d_final;           /* nx, nd */
    double *fail_x;                      /* nx */
    /* filled in by bg_integrate */
    long n_out, n_events, steps, rejected, rhs_calls;
    int status;
    double t_final, fail_t;
    char fail_fn[32];
    char message[256];
    /* appended in version 2 */
    double *y_final;                     /* ny (caller's buffer, may be NULL): outputs at t_final with
                                            the input at t_final */
    long max_steps;                      /* the step budget the run had */
    double h_last;                       /* the last step size attempted (s) */
    /* appended in version 3 */
    int npeak; const int *peak_sel;      /* outputs whose peaks are tracked; peak_sel NULL: all ny (the
                                            peak arrays stay ny long; entries not tracked are NaN) */
} bg_result;

/* Every option at its default (BG_DEFAULT_*; t0 = t1 = 0, h 0, no out_dt, no wall limit, the
   default step budget, energy_err 2 (the energy quadratures integrated, out of the error norm),
   method DOPRI5: set t0, t1 and, for RK4, h). */
void bg_default_options(bg_options *o);
int bg_integrate(const bg_model *m, const bg_options *o, const bg_input *in, const double *p,
                 const double *x0, const double *d0, bg_result *r);
int bg_version(void);
void bg_request_stop(void);
void bg_clear_stop(void);

#ifdef __cplusplus
}
#endif
#endif /* BG_INTEGRATOR_H */
