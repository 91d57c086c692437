/* cvode_driver.c - drive a bridgegen-generated model with SUNDIALS CVODE (>= 6).
 *
 * The generated C is linked as is: its right-hand side goes to CVODE, its guards become
 * CVODE root functions, and at a root the generated jump function sets the new mode before
 * CVODE is re-initialised. This is how the generated models link into any other solver.
 *
 *   cc -O2 -DMODEL_HEADER='"sdof.h"' -DMODEL=sdof -I ../../generated/sdof cvode_driver.c \
 *      ../../generated/sdof/sdof.c -lsundials_cvode -lsundials_nvecserial \
 *      -lsundials_sunmatrixdense -lsundials_sunlinsoldense -lm -o cvode_sdof
 *   ./cvode_sdof record.txt [rtol]
 *
 * Prints "name max min" for every output: sampled 20 times per record interval, an interior
 * extremum refined by the vertex of the parabola through three consecutive samples.
 * Units: those of the model (kN, m, s, t).
 */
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
    else if (i == c->n - 1 && s == (double)i) a = c->acc[i];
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

static int read_record(const char *path, double **acc, long *n, double *dt)
{
    FILE *f = fopen(path, "r");
    char line[256];
    long cap = 8192, k = 0;
    double t0 = 0.0, t1 = 0.0, *a = malloc(sizeof(double) * (size_t)cap);
    if (!f || !a) return 1;
    while (fgets(line, sizeof line, f)) {
        double ti, ai;
        if (line[0] == '#' || sscanf(line, "%lf %lf", &ti, &ai) != 2) continue;
        if (k == cap) { cap *= 2; a = realloc(a, sizeof(double) * (size_t)cap); if (!a) return 1; }
        if (k == 0) t0 = ti;
        t1 = ti;
        a[k++] = ai;
    }
    fclose(f);
    if (k < 2) return 1;
    *acc = a; *n = k; *dt = (t1 - t0) / (double)(k - 1);
    return 0;
}

int main(int argc, char **argv)
{
    int nx, nd, np, nu, ng, ny, i, rc;
    double rtol = argc > 2 ? atof(argv[2]) : 1e-10;
    ctx_t c;
    SUNContext sun;
    N_Vector y;
    SUNMatrix A;
    SUNLinearSolver LS;
    void *mem;
    double *ymax, *ymin, *yo, *y1, *y2, *p, *d, u[16], t = 0.0;
    long nsamp = 0;
    int *found;
    long j, nroots = 0;
    if (argc < 2) { fprintf(stderr, "usage: %s RECORD [RTOL]\n", argv[0]); return 2; }
    F(dims)(&nx, &nd, &np, &nu, &ng, &ny);
    if (read_record(argv[1], &c.acc, &c.n, &c.dt)) { fprintf(stderr, "%s: cannot read\n", argv[1]); return 2; }
    p = calloc((size_t)np, sizeof(double));
    d = calloc((size_t)(nd + 1), sizeof(double));
    ymax = malloc(sizeof(double) * (size_t)ny); ymin = malloc(sizeof(double) * (size_t)ny);
    yo = malloc(sizeof(double) * (size_t)ny); found = calloc((size_t)(ng + 1), sizeof(int));
    y1 = malloc(sizeof(double) * (size_t)ny); y2 = malloc(sizeof(double) * (size_t)ny);
    /* default parameters come from the model's metadata JSON; here: read them from argv[3] or the model file */
    {
        FILE *pf = fopen(argc > 3 ? argv[3] : "params.txt", "r");
        if (!pf) { fprintf(stderr, "need the default parameters, one per line (params.txt)\n"); return 2; }
        for (i = 0; i < np && fscanf(pf, "%lf", &p[i]) == 1; ++i) {}
        fclose(pf);
    }
    F(derived_params)(p);
    c.p = p; c.d = d; c.nu = nu;
    if (SUNContext_Create(NULL, &sun)) return 1;
    y = N_VNew_Serial(nx, sun);
    F(init_state)(p, N_VGetArrayPointer(y));
    input(&c, 0.0, u);
    F(init_modes)(0.0, N_VGetArrayPointer(y), d, p, u);
    mem = CVodeCreate(CV_BDF, sun);
    CVodeInit(mem, rhs, 0.0, y);
    CVodeSStolerances(mem, rtol, rtol * 1e-2);
    CVodeSetUserData(mem, &c);
    CVodeSetMaxNumSteps(mem, 1000000);
    A = SUNDenseMatrix(nx, nx, sun);
    LS = SUNLinSol_Dense(y, A, sun);
    CVodeSetLinearSolver(mem, LS, A);
    if (ng > 0) CVodeRootInit(mem, ng, roots);
    F(outputs)(0.0, N_VGetArrayPointer(y), d, p, u, yo);
    for (i = 0; i < ny; ++i) ymax[i] = ymin[i] = yo[i];
    for (j = 0; j + 1 < c.n; ++j) {
        int s;
        CVodeSetStopTime(mem, (double)(j + 1) * c.dt);
        for (s = 1; s <= 20; ++s) {
            double tout = ((double)j + 0.05 * s) * c.dt;
            for (;;) {
                rc = CVode(mem, tout, y, &t, CV_NORMAL);
                if (rc == CV_ROOT_RETURN) {
                    int k;
                    CVodeGetRootInfo(mem, found);
                    input(&c, t, u);
                    for (k = 0; k < ng; ++k)
                        if (found[k] == -1) { F(jump)(k, t, N_VGetArrayPointer(y), d, p, u); ++nroots; }
                    CVodeReInit(mem, t, y);
                    continue;
                }
                if (rc < 0) { fprintf(stderr, "CVODE failed (%d) at t = %.17g\n", rc, t); return 1; }
                break;
            }
            input(&c, t, u);
            F(outputs)(t, N_VGetArrayPointer(y), d, p, u, yo);
            for (i = 0; i < ny; ++i) {
                if (yo[i] > ymax[i]) ymax[i] = yo[i];
                if (yo[i] < ymin[i]) ymin[i] = yo[i];
                if (nsamp >= 2) {   /* y2, y1, yo: an extremum at y1 is refined by the parabola's vertex */
                    double a = y2[i], b = y1[i], cc = yo[i], den = a - 2.0 * b + cc;
                    if (den != 0.0 && ((b >= a && b >= cc) || (b <= a && b <= cc))) {
                        double v = b - 0.125 * (a - cc) * (a - cc) / den;
                        if (v > ymax[i]) ymax[i] = v;
                        if (v < ymin[i]) ymin[i] = v;
                    }
                }
                y2[i] = y1[i];
                y1[i] = yo[i];
            }
            ++nsamp;
        }
    }
    printf("# %ld roots\n", nroots);
    for (i = 0; i < ny; ++i) printf("%s %.12e %.12e\n", F(name)(5, i), ymax[i], ymin[i]);
    N_VDestroy(y); SUNMatDestroy(A); SUNLinSolFree(LS); CVodeFree(&mem); SUNContext_Free(&sun);
    return 0;
}
