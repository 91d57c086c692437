/* cvode_driver.c - drive a bridgegen-generated model with SUNDIALS CVODE (>= 6).
 *
 * The generated C is linked as is: its right-hand side goes to CVODE (BDF, dense Newton), its
 * guards become CVODE root functions (falling crossings), and at a root the generated jump
 * function sets the new mode before CVODE is re-initialised. The event rules are those of the
 * native integrator (generator/runtime/bg_integrator.c), so both give the same events:
 *
 *  - a guard is armed once it has been > 0; an armed guard fires when it falls to <= 0;
 *  - after a jump every guard of the same element is re-armed by its sign, and any other armed
 *    guard that is <= 0 fires at the same instant (a cascade, guard-index order, at most 64);
 *  - a guard that is not armed (<= 0, e.g. exactly 0 at the start of a mode: a contact that
 *    begins at zero force) and is < 0 at the next check point fires at the previous check point
 *    (the restart time). CVODE itself never reports such a guard: a root function that is zero
 *    where the integration starts is not a sign change. So every CVODE return (each output
 *    sample, each root) is a check point; on such a guard the driver goes back to the previous
 *    check point, fires it there and re-initialises CVODE.
 *
 * Peaks: every output is sampled 20 times per record interval and at both sides of every event;
 * an interior extremum is refined by the vertex of the parabola through three consecutive
 * samples of one mode (the history restarts at every event: outputs may jump with the mode).
 *
 * Parameters: the defaults of the user parameters come from the model's IR metadata
 * <model>.json (emitted beside the model; its model hash must match the compiled code);
 * NAME=VALUE arguments override them; the derived constants are then filled by
 * <model>_derived_params.
 *
 *   make MODEL=won2008_N_L                  (or GEN=path/to/model/folder MODEL=name)
 *   ./cvode_won2008_N_L record.txt ../../generated/won2008_N_L/won2008_N_L.json [--rtol R] [mu=0.04 ...]
 *
 * Uniform excitation only (one ground acceleration; multi-support models are refused).
 * record.txt: two columns, time (s) and ground acceleration (m/s^2), equally spaced.
 * Prints "# roots N", "# event GUARD MODE_BEFORE COUNT" for every (guard, mode) that fired,
 * then "name max min final" for every output. Units: those of the model (kN, m, s, t).
 * Bad input: one line on stderr naming the file and the problem, exit code 2.
 */
#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cvode/cvode.h>
#include <nvector/nvector_serial.h>
#include <sundials/sundials_context.h>
#include <sunlinsol/sunlinsol_dense.h>
#include <sunmatrix/sunmatrix_dense.h>

#include MODEL_HEADER

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#define F(name) CAT(MODEL, CAT(_, name))

#define KIND_P 2
#define KIND_Y 5
#define MAX_MODES 8
#define MAX_CASCADE 64
#define NSUB 20

typedef struct {
    double *p, *d, *acc;
    long n;
    double dt;
    int nu;
} ctx_t;

static void input(const ctx_t *c, double t, double *u)
{
    double s = t / c->dt;
    long i = (long)floor(s);
    int k;
    double a = 0.0;
    if (i >= 0 && i < c->n - 1) a = c->acc[i] + (c->acc[i + 1] - c->acc[i]) * (s - (double)i);
    else if (i >= c->n - 1) a = c->acc[c->n - 1];
    for (k = 0; k < c->nu; ++k) u[k] = 0.0;
    u[0] = a;    /* uniform excitation: the single ground acceleration input */
}

static int rhs(sunrealtype t, N_Vector y, N_Vector yd, void *ud)
{
    ctx_t *c = (ctx_t *)ud;
    double u[16];
    input(c, t, u);
    return F(rhs)(t, N_VGetArrayPointer(y), c->d, c->p, u, N_VGetArrayPointer(yd));
}

static int roots(sunrealtype t, N_Vector y, sunrealtype *g, void *ud)
{
    ctx_t *c = (ctx_t *)ud;
    double u[16];
    input(c, t, u);
    return F(guards)(t, N_VGetArrayPointer(y), c->d, c->p, u, g);
}

/* CVODE's messages: errors on one line, warnings (e.g. "root functions identically 0 at the end of
   the first step": the zero-start guards, handled above) not at all. */
static void cv_message(int code, const char *module, const char *function, char *msg, void *ud)
{
    (void)ud;
    if (code < 0) fprintf(stderr, "%s %s: %s\n", module, function, msg);
}

static int die(const char *file, const char *msg)
{
    fprintf(stderr, "%s: %s\n", file, msg);
    return 2;
}

static int read_record(const char *path, double **acc, long *n, double *dt)
{
    FILE *f = fopen(path, "r");
    char line[512];
    long cap = 8192, k = 0;
    double t0 = 0.0, t1 = 0.0, *a;
    if (!f) return 1;
    a = malloc(sizeof(double) * (size_t)cap);
    if (!a) { fclose(f); return 1; }
    while (fgets(line, sizeof line, f)) {
        double ti, ai;
        if (line[0] == '#' || sscanf(line, "%lf %lf", &ti, &ai) != 2) continue;
        if (k == cap) {
            double *b = realloc(a, sizeof(double) * (size_t)(cap *= 2));
            if (!b) { free(a); fclose(f); return 1; }
            a = b;
        }
        if (k == 0) t0 = ti;
        t1 = ti;
        a[k++] = ai;
    }
    fclose(f);
    if (k < 2 || !(t1 > t0)) { free(a); return 1; }
    *acc = a; *n = k; *dt = (t1 - t0) / (double)(k - 1);
    return 0;
}

/* ------------------------------------------------------------------ a small JSON reader --
   Reads the metadata as data: the top-level "model_hash" string and, in the top-level "params"
   array, each object's "name" and "default". Everything else is skipped. */

typedef struct { const char *s; size_t i, n; int bad; } js_t;

static void js_ws(js_t *j) { while (j->i < j->n && isspace((unsigned char)j->s[j->i])) j->i++; }

static int js_string(js_t *j, char *out, size_t cap)
{
    size_t k = 0;
    js_ws(j);
    if (j->i >= j->n || j->s[j->i] != '"') return j->bad = 1, 0;
    j->i++;
    while (j->i < j->n && j->s[j->i] != '"') {
        char ch = j->s[j->i++];
        if (ch == '\\') {
            if (j->i >= j->n) return j->bad = 1, 0;
            ch = j->s[j->i++];
            if (ch == 'u') { j->i += 4; ch = '?'; }
            else if (ch == 'n') ch = '\n';
            else if (ch == 't') ch = '\t';
        }
        if (out && k + 1 < cap) out[k++] = ch;
    }
    if (j->i >= j->n) return j->bad = 1, 0;
    j->i++;
    if (out && cap) out[k] = '\0';
    return 1;
}

static void js_skip(js_t *j, int depth)
{
    js_ws(j);
    if (j->i >= j->n || depth > 64) { j->bad = 1; return; }
    if (j->s[j->i] == '"') { js_string(j, NULL, 0); return; }
    if (j->s[j->i] == '{' || j->s[j->i] == '[') {
        char close = j->s[j->i] == '{' ? '}' : ']';
        int obj = close == '}';
        j->i++;
        js_ws(j);
        if (j->i < j->n && j->s[j->i] == close) { j->i++; return; }
        for (;;) {
            if (obj) {
                js_string(j, NULL, 0);
                js_ws(j);
                if (j->i >= j->n || j->s[j->i] != ':') { j->bad = 1; return; }
                j->i++;
            }
            js_skip(j, depth + 1);
            if (j->bad) return;
            js_ws(j);
            if (j->i < j->n && j->s[j->i] == ',') { j->i++; continue; }
            if (j->i < j->n && j->s[j->i] == close) { j->i++; return; }
            j->bad = 1;
            return;
        }
    }
    while (j->i < j->n && !strchr(",]} \t\r\n", j->s[j->i])) j->i++;   /* number, true, false, null */
}

typedef struct { char name[128]; double value; int has_value, user, slot; } jparam_t;

static int read_meta(const char *path, char *hash, size_t hcap, char *exc, size_t ecap, jparam_t **out, int *nout)
{
    FILE *f = fopen(path, "rb");
    long len;
    char *buf, key[128];
    js_t j;
    jparam_t *ps = NULL;
    int np = 0, cap = 0, seen_params = 0;
    if (!f) return 1;
    fseek(f, 0, SEEK_END);
    len = ftell(f);
    fseek(f, 0, SEEK_SET);
    buf = malloc((size_t)len + 1);
    if (!buf || fread(buf, 1, (size_t)len, f) != (size_t)len) { fclose(f); free(buf); return 1; }
    fclose(f);
    buf[len] = '\0';
    j.s = buf; j.i = 0; j.n = (size_t)len; j.bad = 0;
    hash[0] = '\0';
    exc[0] = '\0';
    js_ws(&j);
    if (j.i >= j.n || buf[j.i] != '{') { free(buf); return 1; }
    j.i++;
    for (;;) {
        js_ws(&j);
        if (j.i < j.n && buf[j.i] == '}') break;
        if (!js_string(&j, key, sizeof key)) break;
        js_ws(&j);
        if (j.i >= j.n || buf[j.i] != ':') { j.bad = 1; break; }
        j.i++;
        js_ws(&j);
        if (!strcmp(key, "model_hash")) js_string(&j, hash, hcap);
        else if (!strcmp(key, "excitation")) js_string(&j, exc, ecap);
        else if (!strcmp(key, "params") && j.i < j.n && buf[j.i] == '[') {
            seen_params = 1;
            j.i++;
            js_ws(&j);
            while (!j.bad && j.i < j.n && buf[j.i] != ']') {
                jparam_t q;
                memset(&q, 0, sizeof q);
                js_ws(&j);
                if (j.i >= j.n || buf[j.i] != '{') { j.bad = 1; break; }
                j.i++;
                for (;;) {
                    char k2[64];
                    js_ws(&j);
                    if (j.i < j.n && buf[j.i] == '}') { j.i++; break; }
                    if (!js_string(&j, k2, sizeof k2)) break;
                    js_ws(&j);
                    if (j.i >= j.n || buf[j.i] != ':') { j.bad = 1; break; }
                    j.i++;
                    js_ws(&j);
                    if (!strcmp(k2, "name")) js_string(&j, q.name, sizeof q.name);
                    else if (!strcmp(k2, "kind")) {
                        char kind[32];
                        js_string(&j, kind, sizeof kind);
                        q.user = !strcmp(kind, "user") || !strcmp(kind, "load_time");   /* p[0 .. NP_USER) */
                    }
                    else if (!strcmp(k2, "default") && j.i < j.n && buf[j.i] != 'n') {
                        char *end;
                        q.value = strtod(buf + j.i, &end);
                        if (end == buf + j.i) { j.bad = 1; break; }
                        j.i = (size_t)(end - buf);
                        q.has_value = 1;
                    } else js_skip(&j, 1);
                    js_ws(&j);
                    if (j.i < j.n && buf[j.i] == ',') j.i++;
                }
                if (j.bad) break;
                if (np == cap) {
                    jparam_t *b = realloc(ps, sizeof *ps * (size_t)(cap = cap ? 2 * cap : 64));
                    if (!b) { j.bad = 1; break; }
                    ps = b;
                }
                ps[np++] = q;
                js_ws(&j);
                if (j.i < j.n && buf[j.i] == ',') j.i++;
                js_ws(&j);
            }
            if (!j.bad && j.i < j.n) j.i++;   /* ']' */
        } else js_skip(&j, 1);
        if (j.bad) break;
        js_ws(&j);
        if (j.i < j.n && buf[j.i] == ',') j.i++;
    }
    free(buf);
    if (j.bad || !seen_params || !hash[0]) { free(ps); return 1; }
    *out = ps; *nout = np;
    return 0;
}

/* ------------------------------------------------------------------ the run ---------------- */

typedef struct {
    int nx, nd, np, nu, ng, ny;
    ctx_t c;
    double *x, *xc, *dc, *g, *gc, *ge, *yo, *ymax, *ymin, *y1, *y2, u[16], tc;
    unsigned char *armed, *due;
    int *found, nhist, cascade;
    long nroots, *count;
} run_t;

static int outputs_at(run_t *r, double t, const double *x, int history)
{
    int i;
    input(&r->c, t, r->u);
    if (F(outputs)(t, x, r->c.d, r->c.p, r->u, r->yo) < 0) return -1;
    for (i = 0; i < r->ny; ++i) {
        double yv = r->yo[i];
        if (yv > r->ymax[i]) r->ymax[i] = yv;
        if (yv < r->ymin[i]) r->ymin[i] = yv;
        if (history && r->nhist >= 2) {   /* y2, y1, yo: an extremum at y1 refined by the parabola's vertex */
            double a = r->y2[i], b = r->y1[i], cc = yv, den = a - 2.0 * b + cc;
            if (den != 0.0 && ((b >= a && b >= cc) || (b <= a && b <= cc))) {
                double v = b - 0.125 * (a - cc) * (a - cc) / den;
                if (v > r->ymax[i]) r->ymax[i] = v;
                if (v < r->ymin[i]) r->ymin[i] = v;
            }
        }
        r->y2[i] = r->y1[i];
        r->y1[i] = yv;
    }
    r->nhist = history ? r->nhist + 1 : 0;
    return 0;
}

static int guards_at(run_t *r, double t, const double *x, double *g)
{
    input(&r->c, t, r->u);
    return F(guards)(t, x, r->c.d, r->c.p, r->u, g) < 0 ? -1 : 0;
}

/* Fire the guards marked in r->due at (t, x) and every cascading event (the native rules). */
static int fire(run_t *r, double t, double *x)
{
    int k;
    if (guards_at(r, t, x, r->ge)) return -1;
    for (k = 0; k < r->ng; ++k) if (r->armed[k] && r->ge[k] <= 0.0) r->due[k] = 1;
    for (;;) {
        int kk = -1, mi, mb;
        for (k = 0; k < r->ng; ++k) if (r->due[k]) { kk = k; break; }
        if (kk < 0) break;
        if (++r->cascade > MAX_CASCADE) {
            fprintf(stderr, "event cascade: more than %d events at t = %.17g s (last guard %d)\n", MAX_CASCADE, t, kk);
            return -1;
        }
        mi = F(guard_mode)(kk);
        mb = mi >= 0 ? (int)r->c.d[mi] : 0;
        input(&r->c, t, r->u);
        if (F(jump)(kk, t, x, r->c.d, r->c.p, r->u) < 0) {
            fprintf(stderr, "jump of guard %d failed at t = %.17g s\n", kk, t);
            return -1;
        }
        if (mb >= 0 && mb < MAX_MODES) r->count[kk * MAX_MODES + mb]++;
        r->nroots++;
        if (guards_at(r, t, x, r->ge)) return -1;
        for (k = 0; k < r->ng; ++k) {
            if (F(guard_mode)(k) == mi) { r->armed[k] = (unsigned char)(r->ge[k] > 0.0); r->due[k] = 0; }
            else r->due[k] = (unsigned char)(r->armed[k] && r->ge[k] <= 0.0);
        }
    }
    return 0;
}

/* The lowest-index guard that is not armed, was <= 0 at the check point and is < 0 now; -1 if none. */
static int zero_start(const run_t *r)
{
    int k;
    for (k = 0; k < r->ng; ++k)
        if (!r->armed[k] && r->gc[k] <= 0.0 && r->g[k] < 0.0) return k;
    return -1;
}

static void checkpoint(run_t *r, double t, const double *x, const double *g)
{
    int k;
    r->tc = t;
    memcpy(r->xc, x, sizeof(double) * (size_t)r->nx);
    memcpy(r->gc, g, sizeof(double) * (size_t)r->ng);
    for (k = 0; k < r->ng; ++k) if (g[k] > 0.0) r->armed[k] = 1;
}

int main(int argc, char **argv)
{
    run_t r;
    int i, rc, nj = 0, a;
    double rtol = 1e-10, t = 0.0;
    const char *rec, *meta;
    char hash[128], excitation[32];
    jparam_t *jp = NULL;
    SUNContext sun;
    N_Vector y;
    SUNMatrix A;
    SUNLinearSolver LS;
    void *mem;
    long j;
    memset(&r, 0, sizeof r);
    if (argc < 3) {
        fprintf(stderr, "usage: %s RECORD MODEL.json [--rtol R] [NAME=VALUE ...]\n", argv[0]);
        return 2;
    }
    rec = argv[1];
    meta = argv[2];
    F(dims)(&r.nx, &r.nd, &r.np, &r.nu, &r.ng, &r.ny);
    if (r.nu > 16) return die(argv[0], "more than 16 inputs: not a uniform-excitation model");
    if (read_record(rec, &r.c.acc, &r.c.n, &r.c.dt))
        return die(rec, "cannot read a record of two columns (time s, acceleration m/s^2) with at least two rows");
    if (read_meta(meta, hash, sizeof hash, excitation, sizeof excitation, &jp, &nj))
        return die(meta, "cannot read the model metadata (JSON with params and model_hash)");
    if (strcmp(hash, F(model_hash)()) != 0) return die(meta, "key 'model_hash': metadata of another model than the compiled one");
    if (strcmp(excitation, "uniform") != 0)
        return die(meta, "key 'excitation': only uniform excitation is driven by this example (one ground acceleration)");
    r.c.p = calloc((size_t)r.np + 1, sizeof(double));
    r.c.d = calloc((size_t)r.nd + 1, sizeof(double));
    {   /* every user parameter of the metadata is a parameter of the compiled model, with a default */
        int q;
        for (q = 0; q < nj; ++q) {
            char msg[256];
            jp[q].slot = -1;
            if (!jp[q].user) continue;
            for (i = 0; i < r.np; ++i) if (!strcmp(F(name)(KIND_P, i), jp[q].name)) break;
            if (i == r.np || !jp[q].has_value || !isfinite(jp[q].value)) {
                snprintf(msg, sizeof msg, "key 'params': user parameter '%s' %s", jp[q].name,
                         i == r.np ? "is not in the compiled model" : "has no finite default");
                return die(meta, msg);
            }
            jp[q].slot = i;
            r.c.p[i] = jp[q].value;
        }
    }
    for (a = 3; a < argc; ++a) {
        char *eq = strchr(argv[a], '='), *end;
        double v;
        if (!strcmp(argv[a], "--rtol") && a + 1 < argc) {
            rtol = strtod(argv[++a], &end);
            if (*end || !(rtol > 0.0)) return die(argv[a], "--rtol needs a positive number");
            continue;
        }
        if (!eq) return die(argv[a], "expected NAME=VALUE or --rtol R");
        *eq = '\0';
        v = strtod(eq + 1, &end);
        if (!eq[1] || *end || !isfinite(v)) return die(argv[a], "the value is not a finite number");
        for (i = 0; i < nj; ++i) if (jp[i].slot >= 0 && !strcmp(jp[i].name, argv[a])) break;
        if (i == nj) return die(argv[a], "unknown user parameter");
        r.c.p[jp[i].slot] = v;
    }
    free(jp);
    {   /* the topology's domains on the parameters as set (mu >= 0, 0 < e <= 1, ...), as bridgegen's --set */
        char why[400];
        if (F(check_params)(r.c.p, why, (long)sizeof why)) return die(meta, why);
    }
    F(derived_params)(r.c.p);
    r.c.nu = r.nu;
#define ALLOC(v, n, T) if (!((v) = calloc((size_t)(n) + 1, sizeof(T)))) return die(argv[0], "out of memory")
    ALLOC(r.xc, r.nx, double); ALLOC(r.dc, r.nd, double); ALLOC(r.g, r.ng, double); ALLOC(r.gc, r.ng, double);
    ALLOC(r.ge, r.ng, double); ALLOC(r.yo, r.ny, double); ALLOC(r.ymax, r.ny, double); ALLOC(r.ymin, r.ny, double);
    ALLOC(r.y1, r.ny, double); ALLOC(r.y2, r.ny, double); ALLOC(r.armed, r.ng, unsigned char);
    ALLOC(r.due, r.ng, unsigned char); ALLOC(r.found, r.ng, int); ALLOC(r.count, r.ng * MAX_MODES, long);
    if (SUNContext_Create(NULL, &sun)) return 1;
    y = N_VNew_Serial(r.nx, sun);
    r.x = N_VGetArrayPointer(y);
    F(init_state)(r.c.p, r.x);
    input(&r.c, 0.0, r.u);
    F(init_modes)(0.0, r.x, r.c.d, r.c.p, r.u);
    mem = CVodeCreate(CV_BDF, sun);
    CVodeInit(mem, rhs, 0.0, y);
    CVodeSStolerances(mem, rtol, rtol * 1e-2);
    CVodeSetUserData(mem, &r.c);
    CVodeSetErrHandlerFn(mem, cv_message, NULL);
    CVodeSetMaxNumSteps(mem, 10000000);
    A = SUNDenseMatrix(r.nx, r.nx, sun);
    LS = SUNLinSol_Dense(y, A, sun);
    CVodeSetLinearSolver(mem, LS, A);
    if (r.ng > 0) {
        int *dir = malloc(sizeof(int) * (size_t)r.ng);
        CVodeRootInit(mem, r.ng, roots);
        for (i = 0; i < r.ng; ++i) dir[i] = -1;      /* guards fire when they fall to zero */
        CVodeSetRootDirection(mem, dir);
        free(dir);
    }
    for (i = 0; i < r.ny; ++i) { r.ymax[i] = -HUGE_VAL; r.ymin[i] = HUGE_VAL; }
    if (outputs_at(&r, 0.0, r.x, 1)) return die(argv[0], "outputs failed at t = 0");
    if (guards_at(&r, 0.0, r.x, r.g)) return die(argv[0], "guards failed at t = 0");
    for (i = 0; i < r.ng; ++i) r.armed[i] = (unsigned char)(r.g[i] > 0.0);
    checkpoint(&r, 0.0, r.x, r.g);
    for (j = 0; j + 1 < r.c.n; ++j) {
        int s;
        CVodeSetStopTime(mem, (double)(j + 1) * r.c.dt);
        for (s = 1; s <= NSUB; ++s) {
            double tout = s == NSUB ? (double)(j + 1) * r.c.dt : ((double)j + (double)s / NSUB) * r.c.dt;
            for (;;) {
                int k, root;
                rc = CVode(mem, tout, y, &t, CV_NORMAL);
                if (rc < 0) { fprintf(stderr, "CVODE failed (%d) at t = %.17g s\n", rc, t); return 1; }
                root = rc == CV_ROOT_RETURN;
                if (guards_at(&r, t, r.x, r.g)) return die(argv[0], "guards failed");
                k = zero_start(&r);
                if (k >= 0) {
                    /* back to the check point: the guard fires there (CVODE cannot see it) */
                    t = r.tc;
                    memcpy(r.x, r.xc, sizeof(double) * (size_t)r.nx);
                    r.due[k] = 1;
                    if (fire(&r, t, r.x)) return 1;
                    if (outputs_at(&r, t, r.x, 0)) return die(argv[0], "outputs failed");
                    if (guards_at(&r, t, r.x, r.g)) return die(argv[0], "guards failed");
                    checkpoint(&r, t, r.x, r.g);
                    CVodeReInit(mem, t, y);
                    CVodeSetStopTime(mem, (double)(j + 1) * r.c.dt);
                    continue;
                }
                if (root) {
                    int any = 0;
                    CVodeGetRootInfo(mem, r.found);
                    for (k = 0; k < r.ng; ++k) if (r.found[k] == -1) { r.due[k] = 1; any = 1; }
                    if (!any) { checkpoint(&r, t, r.x, r.g); continue; }
                    if (outputs_at(&r, t, r.x, 1)) return die(argv[0], "outputs failed");  /* the event state, old modes */
                    if (fire(&r, t, r.x)) return 1;
                    if (outputs_at(&r, t, r.x, 0)) return die(argv[0], "outputs failed");  /* new modes: history restarts */
                    if (guards_at(&r, t, r.x, r.g)) return die(argv[0], "guards failed");
                    checkpoint(&r, t, r.x, r.g);
                    CVodeReInit(mem, t, y);
                    CVodeSetStopTime(mem, (double)(j + 1) * r.c.dt);
                    continue;
                }
                break;
            }
            r.cascade = 0;
            if (outputs_at(&r, t, r.x, 1)) return die(argv[0], "outputs failed");
            checkpoint(&r, t, r.x, r.g);
        }
    }
    printf("# roots %ld\n", r.nroots);
    for (i = 0; i < r.ng * MAX_MODES; ++i)
        if (r.count[i]) printf("# event %d %d %ld\n", i / MAX_MODES, i % MAX_MODES, r.count[i]);
    input(&r.c, t, r.u);
    F(outputs)(t, r.x, r.c.d, r.c.p, r.u, r.yo);
    for (i = 0; i < r.ny; ++i) printf("%s %.17g %.17g %.17g\n", F(name)(KIND_Y, i), r.ymax[i], r.ymin[i], r.yo[i]);
    N_VDestroy(y); SUNMatDestroy(A); SUNLinSolFree(LS); CVodeFree(&mem); SUNContext_Free(&sun);
    return 0;
}
