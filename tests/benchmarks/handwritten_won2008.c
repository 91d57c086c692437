/* A hand-written right-hand side of the reference bridge (variant N-L, no energy states),
 * written the way one would without a generator: constants precomputed once, element forces
 * by mode, then Newton's law mass by mass. It is the baseline of bench_rhs.py and
 * bench_integrator.py; it uses the generated header only for the state/mode index macros,
 * so that it plugs into the same integrator (guards, jumps and outputs are the generated ones).
 * Units: kN, m, s, t. */
#include <math.h>

#include "won2008_N_L.h"

#define XI(n) WON2008_N_L_X_##n
#define DI(n) WON2008_N_L_D_##n
#define PI_(n) WON2008_N_L_P_##n

typedef struct {
    double iMs, iMA, iMc, iMf, iJf;          /* inverse masses */
    double Kfb, Kp, a, cp, Ks, cs, Kr, cr, L;
    double Kref, nexp, xcr, zA, mA, ra;
    double F, cband;                          /* friction: mu N and mu N / eps */
    double S, gap, C, CA2;                    /* pounding */
} hw_consts;

static hw_consts H;

void hw_setup(const double *p);
int hw_rhs(double t, const double *x, const double *d, const double *p, const double *u, double *xdot);

void hw_setup(const double *p)
{
    double ms = p[PI_(m_span)], mc = p[PI_(m_cap)], mf = p[PI_(m_ftg)], J = p[PI_(J_ftg)], L = p[PI_(L_pier)];
    double z = p[PI_(zeta_str)], le = log(p[PI_(e_imp)]), zi = -le / sqrt(3.141592653589793 * 3.141592653589793 + le * le);
    double H_ = p[PI_(H_abut)], B = p[PI_(B_sid)], N = 0.5 * ms * p[PI_(g)];
    H.iMs = 1.0 / ms; H.iMA = 1.0 / p[PI_(m_A)]; H.iMc = 1.0 / mc; H.iMf = 1.0 / mf; H.iJf = 1.0 / J;
    H.Kfb = p[PI_(K_fb)]; H.Kp = p[PI_(K_pier)]; H.a = p[PI_(alpha_pier)];
    H.cp = 2 * z * sqrt(H.Kp * (mc + ms));
    H.Ks = p[PI_(K_sway)]; H.cs = 2 * z * sqrt(H.Ks * (mc + ms + mf));
    H.Kr = p[PI_(K_rock)]; H.cr = 2 * z * sqrt(H.Kr * (J + L * L * (mc + ms)));
    H.L = L;
    H.nexp = p[PI_(backfill_exponent)];
    H.Kref = p[PI_(w_abut)] * p[PI_(DL)] * p[PI_(gamma_fill)] * B * B * B / (H_ * H_) * pow(1000.0 / H_, -H.nexp);
    H.xcr = p[PI_(backfill_x_cr)]; H.zA = p[PI_(zeta_A)]; H.mA = p[PI_(m_A)]; H.ra = p[PI_(ratio_active)];
    H.F = p[PI_(mu)] * N; H.cband = H.F / p[PI_(eps_fric)];
    H.S = p[PI_(S_imp)]; H.gap = p[PI_(gap)];
    H.C = 2 * zi * sqrt(H.S * ms * ms / (ms + ms));
    H.CA2 = 2 * zi * sqrt(H.S * ms * H.mA / (ms + H.mA));
}

static double abutment(double xa, double va, double xm, int mode, double *xmdot)
{
    double K = H.Kref * pow(fmin(xm, H.xcr), -H.nexp);
    int active = mode == 1 || mode == 3;
    double k = active ? H.ra * K : K;
    *xmdot = mode == 2 ? va : (mode == 3 ? -va : 0.0);
    return k * xa + 2.0 * H.zA * sqrt(k * H.mA) * va;
}

static double friction(double v, int mode)
{
    return mode == 0 ? H.cband * v : (mode == 1 ? H.F : -H.F);
}

static double pounding(double delta, double v, int mode, double C)
{
    return mode == 1 ? H.S * (delta - H.gap) + C * v : 0.0;
}

int hw_rhs(double t, const double *x, const double *d, const double *p, const double *u, double *xdot)
{
    const double ag = u[0];
    double xm1, xm2, R1, R2, Rp1, Rp2, fb1, fb2, fb3, fr1, fr2, fr3, j1, j2, j3, dp1, vp1, dp2, vp2;
    int i;
    (void)t; (void)p;
    for (i = 0; i < 11; ++i) xdot[i] = x[11 + i];
    /* abutments: x = -u_A1 (A1 pushes into its backfill towards -x), x = +u_A2 */
    R1 = abutment(-x[XI(u_A1)], -x[XI(u_A1_dot)], x[XI(backfill_A1_xm)], (int)d[DI(backfill_A1)], &xm1);
    R2 = abutment(x[XI(u_A2)], x[XI(u_A2_dot)], x[XI(backfill_A2_xm)], (int)d[DI(backfill_A2)], &xm2);
    xdot[XI(backfill_A1_xm)] = xm1;
    xdot[XI(backfill_A2_xm)] = xm2;
    /* piers: bilinear on u_cap - u_ftg - L theta */
    dp1 = x[XI(u_P1_cap)] - x[XI(u_P1_ftg)] - H.L * x[XI(th_P1_ftg)];
    vp1 = x[XI(u_P1_cap_dot)] - x[XI(u_P1_ftg_dot)] - H.L * x[XI(th_P1_ftg_dot)];
    dp2 = x[XI(u_P2_cap)] - x[XI(u_P2_ftg)] - H.L * x[XI(th_P2_ftg)];
    vp2 = x[XI(u_P2_cap_dot)] - x[XI(u_P2_ftg_dot)] - H.L * x[XI(th_P2_ftg_dot)];
    Rp1 = H.a * H.Kp * dp1 + (1 - H.a) * H.Kp * x[XI(pier_P1_z)] + H.cp * vp1;
    Rp2 = H.a * H.Kp * dp2 + (1 - H.a) * H.Kp * x[XI(pier_P2_z)] + H.cp * vp2;
    xdot[XI(pier_P1_z)] = (int)d[DI(pier_P1)] == 0 ? vp1 : 0.0;
    xdot[XI(pier_P2_z)] = (int)d[DI(pier_P2)] == 0 ? vp2 : 0.0;
    /* fixed bearings */
    fb1 = H.Kfb * (x[XI(u_S1)] - x[XI(u_A1)]);
    fb2 = H.Kfb * (x[XI(u_S2)] - x[XI(u_P1_cap)]);
    fb3 = H.Kfb * (x[XI(u_S3)] - x[XI(u_P2_cap)]);
    /* movable bearings */
    fr1 = friction(x[XI(u_S1_dot)] - x[XI(u_P1_cap_dot)], (int)d[DI(bearing_S1_P1)]);
    fr2 = friction(x[XI(u_S2_dot)] - x[XI(u_P2_cap_dot)], (int)d[DI(bearing_S2_P2)]);
    fr3 = friction(x[XI(u_S3_dot)] - x[XI(u_A2_dot)], (int)d[DI(bearing_S3_A2)]);
    /* joints */
    j1 = pounding(x[XI(u_S1)] - x[XI(u_S2)], x[XI(u_S1_dot)] - x[XI(u_S2_dot)], (int)d[DI(joint_A1_P1)], H.C);
    j2 = pounding(x[XI(u_S2)] - x[XI(u_S3)], x[XI(u_S2_dot)] - x[XI(u_S3_dot)], (int)d[DI(joint_P1_P2)], H.C);
    j3 = pounding(x[XI(u_S3)] - x[XI(u_A2)], x[XI(u_S3_dot)] - x[XI(u_A2_dot)], (int)d[DI(joint_P2_A2)], H.CA2);
    /* footings */
    {
        double s1 = H.Ks * x[XI(u_P1_ftg)] + H.cs * x[XI(u_P1_ftg_dot)];
        double s2 = H.Ks * x[XI(u_P2_ftg)] + H.cs * x[XI(u_P2_ftg_dot)];
        double r1 = H.Kr * x[XI(th_P1_ftg)] + H.cr * x[XI(th_P1_ftg_dot)];
        double r2 = H.Kr * x[XI(th_P2_ftg)] + H.cr * x[XI(th_P2_ftg_dot)];
        xdot[XI(u_P1_ftg_dot)] = -ag - H.iMf * (s1 - Rp1);
        xdot[XI(u_P2_ftg_dot)] = -ag - H.iMf * (s2 - Rp2);
        xdot[XI(th_P1_ftg_dot)] = -H.iJf * (r1 - H.L * Rp1);
        xdot[XI(th_P2_ftg_dot)] = -H.iJf * (r2 - H.L * Rp2);
    }
    xdot[XI(u_S1_dot)] = -ag - H.iMs * (fb1 + fr1 + j1);
    xdot[XI(u_A1_dot)] = -ag - H.iMA * (-R1 - fb1);
    xdot[XI(u_S2_dot)] = -ag - H.iMs * (fb2 + fr2 - j1 + j2);
    xdot[XI(u_P1_cap_dot)] = -ag - H.iMc * (Rp1 - fb2 - fr1);
    xdot[XI(u_S3_dot)] = -ag - H.iMs * (fb3 + fr3 - j2 + j3);
    xdot[XI(u_P2_cap_dot)] = -ag - H.iMc * (Rp2 - fb3 - fr2);
    xdot[XI(u_A2_dot)] = -ag - H.iMA * (R2 - fr3 - j3);
    return 0;
}
