/* The field of an axially polarized cylinder, compiled (magchain.physics.cylinder).
 *
 * magchain.physics.cylinder.unit_axial_field, magchain.physics.elliptic.cel and the part of
 * cylinder_field after the observers' axial coordinates (a matrix product, left to NumPy)
 * operation for operation: the same IEEE operations in the same order on every element, and the iteration of
 * cel run on all elements in lockstep until all have converged (as the vectorized version
 * does), so the results are the NumPy ones to the last bit. Compile without contracting
 * multiplications and additions into fused ones (-ffp-contract=off), which would round
 * differently.
 */
#include <math.h>

#if defined(_WIN32)
#define MC_EXPORT __declspec(dllexport)
#else
#define MC_EXPORT __attribute__((visibility("default")))
#endif

#define MC_CEL_MAX_ITER 60

/* Bulirsch's cel(kc, p, c, s) of n elements in place: on return s holds the values (where
 * kc = 0 the caller puts NaN); p and c are overwritten; work holds 3n doubles. tol: the relative convergence
 * tolerance (sqrt of the machine epsilon). */
static void mc_cel(int n, double *kc, double *p, double *c, double *s, double tol,
                   double *work) {
    double *em = work, *qc = work + n, *kk = work + 2 * n;
    for (int i = 0; i < n; ++i) {
        if (p[i] <= 0.0) { /* Bulirsch's transformation to a positive p */
            double f = kc[i] * kc[i];
            double q = (1.0 - f) * (s[i] - c[i] * p[i]);
            double g = 1.0 - p[i];
            f = f - p[i];
            double pn = sqrt(f / g);
            double cn = (c[i] - s[i]) / g;
            s[i] = -q / (g * g * pn) + cn * pn;
            c[i] = cn;
            p[i] = pn;
        } else {
            p[i] = sqrt(p[i]);
            s[i] = s[i] / p[i];
        }
        em[i] = 1.0;
        qc[i] = kc[i] == 0.0 ? 1.0 : fabs(kc[i]);
        kk[i] = qc[i];
    }
    for (int it = 0; it < MC_CEL_MAX_ITER; ++it) {
        int done = 1;
        for (int i = 0; i < n; ++i) {
            double g = kk[i] / p[i];
            double cn = c[i] + s[i] / p[i];
            s[i] = 2.0 * (s[i] + c[i] * g);
            c[i] = cn;
            p[i] = p[i] + g;
            g = em[i];
            em[i] = em[i] + qc[i];
            if (!(fabs(g - qc[i]) <= g * tol)) done = 0;
        }
        if (done) break;
        for (int i = 0; i < n; ++i) {
            qc[i] = 2.0 * sqrt(kk[i]);
            kk[i] = qc[i] * em[i];
        }
    }
    const double half_pi = 0.5 * 3.14159265358979323846;
    for (int i = 0; i < n; ++i) {
        double out = half_pi * (s[i] + c[i] * em[i]) / (em[i] * (em[i] + p[i]));
        s[i] = out;
    }
}

/* (B_r, B_z) of unit_axial_field at n observers (z0, r, z in radii); work: 32n doubles.
 * Returns 0. */
MC_EXPORT int magchain_unit_axial(int n, const double *z0, const double *r, const double *z,
                                  double tol, double *b_r, double *b_z, double *work) {
    int m = 4 * n;
    double *kc = work, *p = work + m, *c = work + 2 * m, *s = work + 3 * m, *zero = work + 4 * m;
    const double pi = 3.14159265358979323846;
    for (int i = 0; i < n; ++i) {
        double zp = z[i] + z0[i], zm = z[i] - z0[i];
        double dp = 1.0 + r[i], dm = 1.0 - r[i];
        double k_p = sqrt((zp * zp + dm * dm) / (zp * zp + dp * dp));
        double k_m = sqrt((zm * zm + dm * dm) / (zm * zm + dp * dp));
        double gamma = dm / dp;
        kc[i] = k_p;
        kc[n + i] = k_m;
        kc[2 * n + i] = k_p;
        kc[3 * n + i] = k_m;
        p[i] = 1.0;
        p[n + i] = 1.0;
        p[2 * n + i] = gamma * gamma;
        p[3 * n + i] = gamma * gamma;
        s[i] = -1.0;
        s[n + i] = -1.0;
        s[2 * n + i] = gamma;
        s[3 * n + i] = gamma;
    }
    for (int i = 0; i < m; ++i) c[i] = 1.0;
    for (int i = 0; i < m; ++i) zero[i] = kc[i] == 0.0; /* NaN there, as cel */
    mc_cel(m, kc, p, c, s, tol, work + 5 * m);
    for (int i = 0; i < m; ++i)
        if (zero[i] != 0.0) s[i] = NAN;
    for (int i = 0; i < n; ++i) {
        double zp = z[i] + z0[i], zm = z[i] - z0[i];
        double dp = 1.0 + r[i];
        double sq_p = sqrt(zp * zp + dp * dp);
        double sq_m = sqrt(zm * zm + dp * dp);
        b_r[i] = (s[i] / sq_p - s[n + i] / sq_m) / pi;
        b_z[i] = (zp * s[2 * n + i] / sq_p - zm * s[3 * n + i] / sq_m) / (pi * dp);
    }
    return 0;
}

/* B (n, 3, row-major) of cylinder_field at observers q (n, 3, row-major: the points less the
 * magnet's centre) with axial coordinates z = q a (n) along the unit axis a (3), of a cylinder
 * of radius `radius`, half length `half` in radii and remanence `remanence`; work: 38n doubles.
 * Returns 0. */
MC_EXPORT int magchain_cylinder_field(int n, const double *q, const double *z, const double *a,
                                      double radius, double half, double remanence, double tol,
                                      double *b, double *work) {
    double *z0 = work, *rr = work + n, *zr = work + 2 * n, *r = work + 3 * n;
    double *b_r = work + 4 * n, *b_z = work + 5 * n, *rest = work + 6 * n;
    for (int i = 0; i < n; ++i) {
        double x0 = q[3 * i] - z[i] * a[0];
        double x1 = q[3 * i + 1] - z[i] * a[1];
        double x2 = q[3 * i + 2] - z[i] * a[2];
        r[i] = sqrt((x0 * x0 + x1 * x1) + x2 * x2);
        z0[i] = half;
        rr[i] = r[i] / radius;
        zr[i] = z[i] / radius;
    }
    magchain_unit_axial(n, z0, rr, zr, tol, b_r, b_z, rest);
    for (int i = 0; i < n; ++i) {
        double safe = r[i] > 0.0 ? r[i] : 1.0;
        for (int k = 0; k < 3; ++k) {
            double radial = q[3 * i + k] - z[i] * a[k];
            double rhat = r[i] > 0.0 ? radial / safe : 0.0;
            b[3 * i + k] = remanence * (b_r[i] * rhat + b_z[i] * a[k]);
        }
    }
    return 0;
}

/* magchain.physics.cylinder.dipole_field_and_gradient after its observers' vectors r (k, 3,
 * row-major, from the dipole) and r @ m (its one matrix product, left to NumPy): the field b
 * (k, 3) and its gradient g (k, 3, 3), g[k][a][b] = dB_a/dx_b, of the point dipole m, with km
 * = mu_0 / (4 pi). The sums over three components are NumPy's reductions ((a0 + a1) + a2). */
MC_EXPORT int magchain_dipole_field_gradient(int n, const double *r, const double *m,
                                             const double *mr, double km, double *b,
                                             double *g) {
    for (int k = 0; k < n; ++k) {
        const double *rk = r + 3 * k;
        double r2 = (rk[0] * rk[0] + rk[1] * rk[1]) + rk[2] * rk[2];
        double dist = sqrt(r2); /* dipole_field: norm, r_hat, m . r_hat */
        double rh[3] = {rk[0] / dist, rk[1] / dist, rk[2] / dist};
        double mrh = (m[0] * rh[0] + m[1] * rh[1]) + m[2] * rh[2];
        double f = km / pow(dist, 3.0);
        for (int a = 0; a < 3; ++a) b[3 * k + a] = f * (3.0 * mrh * rh[a] - m[a]);
        double c = 3.0 * km / pow(r2, 2.5), q = 5.0 * (mr[k] / r2);
        for (int a = 0; a < 3; ++a)
            for (int j = 0; j < 3; ++j) {
                double t = m[a] * rk[j] + rk[a] * m[j] + mr[k] * (a == j ? 1.0 : 0.0);
                g[9 * k + 3 * a + j] = c * (t - q * rk[a] * rk[j]);
            }
    }
    return 0;
}
