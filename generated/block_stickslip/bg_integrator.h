/* bg_integrator.h - the shared event integrator of bridgegen (C99).
 *
 * One integrator for every generated model, driven through a table of function pointers
 * (bg_model). Methods: fixed-step classical RK4 (the reference paper's method) and adaptive
 * Dormand-Prince 5(4) with dense output. Guards are scanned at the step end and at interior
 * points of the step's interpolant; crossings are located by Illinois on the interpolant and
 * refined by Newton on the step map itself, then the step is redone exactly to the event
 * time, the jump applied and the method restarted.
 *
 * Event semantics: a guard fires when it falls to <= 0 after having been > 0 since the last
 * restart ("armed"). A guard that is <= 0 at a restart (a root of its own jump, or a grazing
 * contact) is disarmed; if it is negative at the first scan point of the next step it fires
 * at the restart time itself (one that stays exactly 0 does not fire).
 *
 * Peaks of every output are taken at the step ends and interior scan points (RK4: about every
 * 1e-4 s, and at events), each interior extremum refined by the vertex of the parabola through
 * the last three samples.
 *
 * Units are those of the model (kN, m, s, t). Return codes follow SUNDIALS CVODE: model
 * functions return 0 (ok), > 0 (recoverable: the adaptive method retries a smaller step),
 * < 0 (fatal). bg_integrate returns BG_OK or one of the BG_ERR_* codes and fills
 * bg_result.status, .fail_t, .fail_x, .fail_fn and .message on failure.
 */
#ifndef BG_INTEGRATOR_H
#define BG_INTEGRATOR_H

#ifdef __cplusplus
extern "C" {
#endif

#define BG_INTEGRATOR_VERSION 1
#define BG_MAX_MODES 8

typedef int (*bg_rhs_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                         double *xdot);
typedef int (*bg_guards_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                            double *g);
typedef int (*bg_jump_fn)(int k, double t, double *x, double *d, const double *p, const double *u);
typedef int (*bg_init_modes_fn)(double t, const double *x, double *d, const double *p, const double *u);
typedef int (*bg_outputs_fn)(double t, const double *x, const double *d, const double *p, const double *u,
                             double *y);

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
    BG_ERR_ARGS = -8        /* inconsistent arguments */
};

typedef struct bg_options {
    int method;          /* BG_RK4 or BG_DOPRI5 */
    double t0, t1;       /* s */
    double h;            /* RK4 step; DOPRI5 initial step (0: automatic) (s) */
    double rtol, atol;   /* DOPRI5 tolerances */
    double hmax, hmin;   /* DOPRI5 step bounds (s); hmax 0: none */
    int n_scan;          /* interior scan points per step (guards and peaks) */
    int max_cascade;     /* events allowed at one instant */
    long max_steps;      /* 0: unlimited */
    double out_dt;       /* interval of sampled outputs (s); 0: none */
    double event_tol;    /* time tolerance of event location (s) */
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
} bg_result;

void bg_default_options(bg_options *o);
int bg_integrate(const bg_model *m, const bg_options *o, const bg_input *in, const double *p,
                 const double *x0, const double *d0, bg_result *r);
int bg_version(void);

#ifdef __cplusplus
}
#endif
#endif /* BG_INTEGRATOR_H */
