/* The hardware floor: a plain fixed-step RK4 of the stepping IDM (docs/model.md), in C.
 *
 * Same equations as idm_jax (eqs. 3, 4a, 4b, 5 with F_h = sigma0 z), forward drive of
 * the superellipse family for p = 2 (ellipse) or p = 1 (triangle). The linear rise is
 * integrated in physical time; the quarter ellipse in the angle theta with
 * t = t_r + a sin(theta), V = V_max cos(theta) (finite rates at the infinite-slope end,
 * like tests/reference.py). Steps per cycle are split between the segments in
 * proportion to their durations. Compiled by benchmarks/_common.py with `cc -O3
 * -march=native` and called through ctypes.
 */
#include <math.h>

typedef struct {
    double c_p, d33, k_p, m1, m2, F_s, F_c, sigma0, v_s, sigma1, sigma2, n, alpha, beta, gamma;
} Params;

static inline void rates(const Params *P, const double *y, double V, double dt, double dV,
                         double *out) {
    double x1 = y[0], v1 = y[1], x2 = y[2], v2 = y[3], h = y[4], z = y[5];
    double r = v1 / P->v_s;
    double g = P->F_c + (P->F_s - P->F_c) * exp(-r * r);
    double Fh = P->sigma0 * z;
    double q = fabs(Fh / g);
    double qn = (P->n == 1.0) ? q : pow(q, P->n);
    double sgn = (Fh > 0) - (Fh < 0);
    double zdot = v1 - fabs(v1) * sgn * qn;
    double Ff = Fh + P->sigma1 * zdot + P->sigma2 * v1;
    double inner = -P->c_p * (v1 - v2) - P->k_p * (x1 - x2) + (P->k_p * P->d33 * V - P->k_p * h);
    out[0] = v1 * dt;
    out[1] = (inner - Ff) / P->m1 * dt;
    out[2] = v2 * dt;
    out[3] = -inner / P->m2 * dt;
    out[4] = P->alpha * P->d33 * dV - P->beta * fabs(dV) * h - P->gamma * dV * fabs(h);
    out[5] = zdot * dt;
}

/* drive at segment variable s: seg 0 = rise (s = time into the rise), seg 1 = fall */
static inline void drive(int seg, double s, double V_max, double t_r, double a, int ellipse,
                         double *V, double *dt, double *dV) {
    if (seg == 0) {
        *V = V_max * s / t_r; *dt = 1.0; *dV = V_max / t_r;
    } else if (ellipse) {  /* s = theta */
        *V = V_max * cos(s); *dt = a * cos(s); *dV = -V_max * sin(s);
    } else {               /* triangle: s = time into the fall */
        *V = V_max * (1.0 - s / a); *dt = 1.0; *dV = -V_max / a;
    }
}

/* Integrate `cycles` periods with `n_per_cycle` RK4 steps each; y (6) in/out, SI units. */
void idm_rk4(const double *params, double V_max, double T, double t_r, int ellipse,
             int cycles, int n_per_cycle, double *y) {
    Params P = {params[0], params[1], params[2], params[3], params[4], params[5], params[6],
                params[7], params[8], params[9], params[10], params[11], params[12],
                params[13], params[14]};
    double a = T - t_r;
    int n_rise = (int)lround(n_per_cycle * t_r / T);
    if (n_rise < 1) n_rise = 1;
    int n_fall = n_per_cycle - n_rise;
    if (n_fall < 1) n_fall = 1;
    double len[2] = {t_r, ellipse ? M_PI / 2 : a};
    int nseg[2] = {n_rise, n_fall};
    double k1[6], k2[6], k3[6], k4[6], u[6], V, dt, dV;
    for (int c = 0; c < cycles; ++c) {
        for (int seg = 0; seg < 2; ++seg) {
            double h = len[seg] / nseg[seg];
            for (int i = 0; i < nseg[seg]; ++i) {
                double s = i * h;
                drive(seg, s, V_max, t_r, a, ellipse, &V, &dt, &dV);
                rates(&P, y, V, dt, dV, k1);
                for (int j = 0; j < 6; ++j) u[j] = y[j] + 0.5 * h * k1[j];
                drive(seg, s + 0.5 * h, V_max, t_r, a, ellipse, &V, &dt, &dV);
                rates(&P, u, V, dt, dV, k2);
                for (int j = 0; j < 6; ++j) u[j] = y[j] + 0.5 * h * k2[j];
                rates(&P, u, V, dt, dV, k3);
                for (int j = 0; j < 6; ++j) u[j] = y[j] + h * k3[j];
                drive(seg, s + h, V_max, t_r, a, ellipse, &V, &dt, &dV);
                rates(&P, u, V, dt, dV, k4);
                for (int j = 0; j < 6; ++j)
                    y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
            }
        }
    }
}
