/* The second-order test of a stationary point, compiled (magchain.solve.stability).
 *
 * magchain.solve.stability.reduced_hessian's full test step for step: the null space Z of the
 * active rows A from a QR factorization of A' (LAPACK's dgeqrf and dorgqr), the reduced
 * Hessian Z' H Z of the symmetrized H, its smallest eigenpair (dsyevr) and the direction Z v.
 * LAPACK is called through SciPy's pointers with the work sizes SciPy's wrappers pass, and the
 * products through NumPy's own BLAS with the arguments numpy.matmul passes for these arrays, so
 * the eigenvalue and the direction are the Python test's bit for bit
 * (magchain.solve.kernels.CheckedKernel checks that once). The cases the Python test hands to
 * scipy.linalg.null_space or numpy.linalg.eigh (dependent rows, as many rows as variables, a
 * failed eigensolve), and a null space of fewer than two directions, are refused.
 */
#include <math.h>
#include <string.h>

#include "casadi_call.h"
#include "linalg.h"

/* pointers: SciPy's dgeqrf, dorgqr, dsyevr, then NumPy's four (MC_BLAS_POINTERS) */
enum { MC_TEST_POINTERS = 3 + MC_BLAS_POINTERS };

enum { MC_T_DONE = 0, MC_T_REFUSED = 1 };

/* Reals, integers and pointers of the work arrays for nx variables (as chord.c's
 * magchain_work reports them). */
MC_EXPORT int magchain_test_work(void *const *p, int nx, mc_int *n_real, mc_int *n_int,
                                 mc_int *n_ptr) {
    (void)p;
    mc_int n = nx;
    /* the symmetrized H, Q, Z' H, Z' H Z row- and column-major, tau, w, v, the work of the
     * three LAPACK calls */
    *n_real = 2 * n * n + n * n + 2 * n * n + 3 * n + 26 * n + 3 * n + 8;
    *n_int = 10 * n + 8;
    *n_ptr = 0;
    return 0;
}

/* The full test of H (nx, nx) row-major on the rows A (na, nx) row-major: the smallest
 * eigenvalue *w of Z' H Z and the direction (nx) of its eigenvector, Z v / |Z v|. */
MC_EXPORT int magchain_reduced_hessian(void *const *p, int nx, int na, const double *h,
                                       const double *a, double rank_tol, double *w_out,
                                       double *direction, double *wr, int *wi) {
    mc_geqrf geqrf = (mc_geqrf)p[0];
    mc_orgqr orgqr = (mc_orgqr)p[1];
    mc_syevr syevr = (mc_syevr)p[2];
    mc_blas blas;
    mc_blas_load(p + 3, &blas);
    int n = nx, k = nx - na, info = 0;
    if (na < 1 || k < 2) return MC_T_REFUSED;
    size_t nn = (size_t)n * n;
    double *hs = wr, *q = hs + nn, *t = q + nn, *hz = t + nn, *hzc = hz + nn;
    double *tau = hzc + nn, *w = tau + n, *v = w + n, *work = v + n;
    /* null_space: the QR factorization of A' (nx, na) column-major, which is A row-major */
    memcpy(q, a, (size_t)na * n * sizeof(double));
    int lwork = (int)mc_max(3 * na, 1);
    geqrf(&n, &na, q, &n, tau, work, &lwork, &info);
    if (info != 0) return MC_T_REFUSED;
    double dmin = fabs(q[0]), dmax = dmin;
    for (int i = 1; i < na; ++i) {
        double d = fabs(q[i + (size_t)i * n]);
        dmin = np_min(dmin, d);
        dmax = np_max(dmax, d);
    }
    if (!(dmin > rank_tol * (1.0 > dmax ? 1.0 : dmax))) return MC_T_REFUSED;
    memset(q + (size_t)na * n, 0, (size_t)k * n * sizeof(double));
    lwork = (int)mc_max(3 * n, 1);
    orgqr(&n, &n, &na, q, &n, tau, work, &lwork, &info);
    if (info != 0) return MC_T_REFUSED;
    const double *z = q + (size_t)na * n; /* (nx, k) column-major */
    /* Z' (0.5 (H + H')) Z */
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
            hs[(size_t)i * n + j] = 0.5 * (h[(size_t)i * n + j] + h[(size_t)j * n + i]);
    memset(t, 0, (size_t)k * n * sizeof(double));
    blas.gemm(MC_ROW_MAJOR, MC_NO_TRANS, MC_NO_TRANS, k, n, n, 1.0, z, n, hs, n, 0.0, t, n);
    memset(hz, 0, (size_t)k * k * sizeof(double));
    blas.gemm(MC_ROW_MAJOR, MC_NO_TRANS, MC_TRANS, k, k, n, 1.0, t, n, z, n, 0.0, hz, k);
    for (int i = 0; i < k; ++i) /* numpy.asfortranarray */
        for (int j = 0; j < k; ++j) hzc[i + (size_t)j * k] = hz[(size_t)i * k + j];
    /* the smallest eigenpair, as scipy.linalg.lapack.dsyevr(range="I", il=1, iu=1) */
    char jobz = 'V', range = 'I', uplo = 'U';
    double vl = 0.0, vu = 1.0, abstol = 0.0;
    int il = 1, iu = 1, m = 0, ldz = k, lw = (int)mc_max(26 * k, 1), liw = (int)mc_max(1, 10 * k);
    int *isuppz = wi, *iwork = wi + 2;
    syevr(&jobz, &range, &uplo, &k, hzc, &k, &vl, &vu, &il, &iu, &abstol, &m, w, v, &ldz, isuppz,
          work, &lw, iwork, &liw, &info);
    if (info != 0) return MC_T_REFUSED;
    /* direction = Z v / |Z v| */
    np_btv(&blas, z, k, n, v, direction);
    double norm = sqrt(np_dot(&blas, n, direction, direction));
    for (int i = 0; i < n; ++i) direction[i] = direction[i] / norm;
    *w_out = w[0];
    return MC_T_DONE;
}
