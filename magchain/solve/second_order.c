/* The second-order test of a stationary point, compiled (magchain.solve.stability).
 *
 * magchain.solve.stability.reduced_hessian's full test step for step: the null space Z of the
 * active rows A from a QR factorization of A' (LAPACK's dgeqrf and dorgqr), the reduced
 * Hessian Z' H Z of the symmetrized H, its smallest eigenpair (dsyevr) and the direction Z v.
 * LAPACK is called through SciPy's pointers with the work sizes SciPy's wrappers pass, and the
 * products through NumPy's own BLAS with the arguments numpy.matmul passes for these arrays, so
 * the eigenvalue and the direction are the Python test's bit for bit
 * (magchain.solve.second_order checks that once). The cases the Python test hands to
 * scipy.linalg.null_space or numpy.linalg.eigh (dependent rows, as many rows as variables, a
 * failed eigensolve), and a null space of fewer than two directions, are refused.
 */
#include <math.h>
#include <string.h>

#include "casadi_call.h"

typedef long long int mc_blas_int; /* NumPy's BLAS: 64-bit integers */
typedef double (*mc_ddot)(mc_blas_int n, const double *x, mc_blas_int incx, const double *y,
                          mc_blas_int incy);
typedef void (*mc_dgemv)(int order, int trans, mc_blas_int m, mc_blas_int n, double alpha,
                         const double *a, mc_blas_int lda, const double *x, mc_blas_int incx,
                         double beta, double *y, mc_blas_int incy);
typedef void (*mc_dgemm)(int order, int ta, int tb, mc_blas_int m, mc_blas_int n, mc_blas_int k,
                         double alpha, const double *a, mc_blas_int lda, const double *b,
                         mc_blas_int ldb, double beta, double *c, mc_blas_int ldc);
typedef void (*mc_geqrf)(int *m, int *n, double *a, int *lda, double *tau, double *work,
                         int *lwork, int *info);
typedef void (*mc_orgqr)(int *m, int *n, int *k, double *a, int *lda, double *tau, double *work,
                         int *lwork, int *info);
typedef void (*mc_syevr)(char *jobz, char *range, char *uplo, int *n, double *a, int *lda,
                         double *vl, double *vu, int *il, int *iu, double *abstol, int *m,
                         double *w, double *z, int *ldz, int *isuppz, double *work, int *lwork,
                         int *iwork, int *liwork, int *info);
enum { MC_ROW_MAJOR = 101, MC_NO_TRANS = 111, MC_TRANS = 112 };

/* pointers: SciPy's dgeqrf, dorgqr, dsyevr, then NumPy's cblas_ddot, cblas_dgemv, cblas_dgemm */
enum { MC_TEST_POINTERS = 6 };

enum { MC_T_DONE = 0, MC_T_REFUSED = 1 };

static int mc_max_int(int a, int b) { return a > b ? a : b; }

/* Reals and integers of the work arrays for nx variables. */
MC_EXPORT int magchain_test_work(int nx, long long *n_real, long long *n_int) {
    long long n = nx;
    /* the symmetrized H, Q, Z' H, Z' H Z row- and column-major, tau, w, v, the work of the
     * three LAPACK calls */
    *n_real = 2 * n * n + n * n + 2 * n * n + 3 * n + 26 * n + 3 * n + 8;
    *n_int = 10 * n + 8;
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
    mc_ddot dot = (mc_ddot)p[3];
    mc_dgemv gemv = (mc_dgemv)p[4];
    mc_dgemm gemm = (mc_dgemm)p[5];
    int n = nx, k = nx - na, info = 0;
    if (na < 1 || k < 2) return MC_T_REFUSED;
    size_t nn = (size_t)n * n;
    double *hs = wr, *q = hs + nn, *t = q + nn, *hz = t + nn, *hzc = hz + nn;
    double *tau = hzc + nn, *w = tau + n, *v = w + n, *work = v + n;
    /* null_space: the QR factorization of A' (nx, na) column-major, which is A row-major */
    memcpy(q, a, (size_t)na * n * sizeof(double));
    int lwork = mc_max_int(3 * na, 1);
    geqrf(&n, &na, q, &n, tau, work, &lwork, &info);
    if (info != 0) return MC_T_REFUSED;
    double dmin = fabs(q[0]), dmax = dmin; /* NumPy's min and max: a NaN wins */
    for (int i = 1; i < na; ++i) {
        double d = fabs(q[i + (size_t)i * n]);
        if (isnan(d) || d < dmin) dmin = d;
        if (isnan(d) || d > dmax) dmax = d;
    }
    if (!(dmin > rank_tol * (1.0 > dmax ? 1.0 : dmax))) return MC_T_REFUSED;
    memset(q + (size_t)na * n, 0, (size_t)k * n * sizeof(double));
    lwork = mc_max_int(3 * n, 1);
    orgqr(&n, &n, &na, q, &n, tau, work, &lwork, &info);
    if (info != 0) return MC_T_REFUSED;
    const double *z = q + (size_t)na * n; /* (nx, k) column-major */
    /* Z' (0.5 (H + H')) Z */
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
            hs[(size_t)i * n + j] = 0.5 * (h[(size_t)i * n + j] + h[(size_t)j * n + i]);
    memset(t, 0, (size_t)k * n * sizeof(double));
    gemm(MC_ROW_MAJOR, MC_NO_TRANS, MC_NO_TRANS, k, n, n, 1.0, z, n, hs, n, 0.0, t, n);
    memset(hz, 0, (size_t)k * k * sizeof(double));
    gemm(MC_ROW_MAJOR, MC_NO_TRANS, MC_TRANS, k, k, n, 1.0, t, n, z, n, 0.0, hz, k);
    for (int i = 0; i < k; ++i) /* numpy.asfortranarray */
        for (int j = 0; j < k; ++j) hzc[i + (size_t)j * k] = hz[(size_t)i * k + j];
    /* the smallest eigenpair, as scipy.linalg.lapack.dsyevr(range="I", il=1, iu=1) */
    char jobz = 'V', range = 'I', uplo = 'U';
    double vl = 0.0, vu = 1.0, abstol = 0.0;
    int il = 1, iu = 1, m = 0, ldz = k, lw = mc_max_int(26 * k, 1), liw = mc_max_int(1, 10 * k);
    int *isuppz = wi, *iwork = wi + 2;
    syevr(&jobz, &range, &uplo, &k, hzc, &k, &vl, &vu, &il, &iu, &abstol, &m, w, v, &ldz, isuppz,
          work, &lw, iwork, &liw, &info);
    if (info != 0) return MC_T_REFUSED;
    /* direction = Z v / |Z v| */
    gemv(MC_ROW_MAJOR, MC_TRANS, k, n, 1.0, z, n, v, 1, 0.0, direction, 1);
    double sq = 0.0;
    sq += dot(n, direction, 1, direction, 1);
    double norm = sqrt(sq);
    for (int i = 0; i < n; ++i) direction[i] = direction[i] / norm;
    *w_out = w[0];
    return MC_T_DONE;
}
