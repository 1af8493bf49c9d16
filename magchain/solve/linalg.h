/* What magchain's C kernels (chord.c, descent.c, second_order.c) share of linear algebra:
 * SciPy's LAPACK routines and NumPy's own CBLAS, called through the addresses Python passes
 * (magchain.solve.kernels), and NumPy's conventions where a kernel must give NumPy's bits.
 *
 * Include it after casadi_call.h (mc_int). NumPy's wheels bundle an OpenBLAS with 64-bit
 * integers: its CBLAS takes mc_int. A product a kernel computes for the Python code is the
 * BLAS call numpy.matmul makes for the same arrays (numpy/_core/src/umath/matmul.c.src), so the
 * results are the same to the last bit; magchain.solve.kernels.CheckedKernel checks that once.
 */
#ifndef MAGCHAIN_LINALG_H
#define MAGCHAIN_LINALG_H

#include <math.h>

/* SciPy's LAPACK (Fortran calling convention, 32-bit integers) */
typedef void (*mc_getrf)(int *m, int *n, double *a, int *lda, int *ipiv, int *info);
typedef void (*mc_getrs)(char *trans, int *n, int *nrhs, double *a, int *lda, int *ipiv,
                         double *b, int *ldb, int *info);
typedef void (*mc_potrf)(char *uplo, int *n, double *a, int *lda, int *info);
typedef void (*mc_potrs)(char *uplo, int *n, int *nrhs, double *a, int *lda, double *b, int *ldb,
                         int *info);
typedef void (*mc_posv)(char *uplo, int *n, int *nrhs, double *a, int *lda, double *b, int *ldb,
                        int *info);
typedef void (*mc_geqrf)(int *m, int *n, double *a, int *lda, double *tau, double *work,
                         int *lwork, int *info);
typedef void (*mc_orgqr)(int *m, int *n, int *k, double *a, int *lda, double *tau, double *work,
                         int *lwork, int *info);
typedef void (*mc_syevr)(char *jobz, char *range, char *uplo, int *n, double *a, int *lda,
                         double *vl, double *vu, int *il, int *iu, double *abstol, int *m,
                         double *w, double *z, int *ldz, int *isuppz, double *work, int *lwork,
                         int *iwork, int *liwork, int *info);

/* NumPy's CBLAS */
typedef double (*mc_ddot)(mc_int n, const double *x, mc_int incx, const double *y, mc_int incy);
typedef void (*mc_dgemv)(int order, int trans, mc_int m, mc_int n, double alpha, const double *a,
                         mc_int lda, const double *x, mc_int incx, double beta, double *y,
                         mc_int incy);
typedef void (*mc_dgemm)(int order, int ta, int tb, mc_int m, mc_int n, mc_int k, double alpha,
                         const double *a, mc_int lda, const double *b, mc_int ldb, double beta,
                         double *c, mc_int ldc);
typedef void (*mc_dsyrk)(int order, int uplo, int trans, mc_int n, mc_int k, double alpha,
                         const double *a, mc_int lda, double beta, double *c, mc_int ldc);
enum { MC_ROW_MAJOR = 101, MC_COL_MAJOR = 102, MC_NO_TRANS = 111, MC_TRANS = 112, MC_UPPER = 121 };

/* The four routines, from four addresses in this order (magchain.solve.kernels.BLAS_ROUTINES) */
enum { MC_BLAS_POINTERS = 4 };
typedef struct {
    mc_ddot dot;
    mc_dgemv gemv;
    mc_dgemm gemm;
    mc_dsyrk syrk;
} mc_blas;

static void mc_blas_load(void *const *p, mc_blas *b) {
    b->dot = (mc_ddot)p[0];
    b->gemv = (mc_dgemv)p[1];
    b->gemm = (mc_dgemm)p[2];
    b->syrk = (mc_dsyrk)p[3];
}

/* u @ v of two vectors of n: 0 + ddot, as NumPy's DOUBLE_dot */
static double np_dot(const mc_blas *b, int n, const double *u, const double *v) {
    double sum = 0.0;
    sum += b->dot(n, u, 1, v, 1);
    return sum;
}

/* B.T @ v (v of m, m and n at least 2) into out (n): B (m, n) row-major, which is also the
 * column-major (n, m) W of W @ v */
static void np_btv(const mc_blas *b, const double *bm, int m, int n, const double *v,
                   double *out) {
    b->gemv(MC_ROW_MAJOR, MC_TRANS, m, n, 1.0, bm, n, v, 1, 0.0, out, 1);
}

/* NumPy's min and max of a running value and the next one: a NaN wins */
static double np_min(double acc, double v) { return isnan(v) || v < acc ? v : acc; }
static double np_max(double acc, double v) { return isnan(v) || v > acc ? v : acc; }

/* 0.5 (H + H') of a square (n, n) in place */
static void mc_symmetrize(double *h, int n) {
    for (int j = 0; j < n; ++j)
        for (int i = j + 1; i < n; ++i) {
            double v = 0.5 * (h[i + (size_t)j * n] + h[j + (size_t)i * n]);
            h[i + (size_t)j * n] = v;
            h[j + (size_t)i * n] = v;
        }
}

/* magchain.solve.stability.hessian_scale of a square (n, n), n at least 1: the largest |H_ii|
 * (NumPy's max, a NaN wins), at least 1 (Python's max(s, 1.0)) */
static double mc_hessian_scale(const double *h, int n) {
    double scale = fabs(h[0]);
    for (int i = 1; i < n; ++i) scale = np_max(scale, fabs(h[i + (size_t)i * n]));
    return 1.0 > scale ? 1.0 : scale;
}

#endif
