/* What magchain's C kernels (chord.c, descent.c) share: calling a CasADi-generated function
 * through the pointers of the library it was loaded from, and reading its outputs.
 *
 * A function is reached through five pointers, in this order: its evaluation, its work sizes,
 * its output sparsity, checkout and release. A sparsity is CasADi's compressed-column format
 * {nrow, ncol, colind[ncol + 1], row[nnz]}, or {nrow, ncol, 1} for a dense one.
 * magchain.compiling.compile_source writes this header into the source that includes it, so
 * the compile cache's key covers it.
 */
#ifndef MAGCHAIN_CASADI_CALL_H
#define MAGCHAIN_CASADI_CALL_H

#include <string.h>

#if defined(_WIN32)
#define MC_EXPORT __declspec(dllexport)
#else
#define MC_EXPORT __attribute__((visibility("default")))
#endif

typedef long long int mc_int; /* casadi_int of the generated code */
typedef int (*mc_eval)(const double **arg, double **res, mc_int *iw, double *w, int mem);
typedef int (*mc_work)(mc_int *sz_arg, mc_int *sz_res, mc_int *sz_iw, mc_int *sz_w);
typedef const mc_int *(*mc_sparsity)(mc_int i);
typedef int (*mc_checkout)(void);
typedef void (*mc_release)(int mem);

typedef struct {
    mc_eval eval;
    mc_work work;
    mc_sparsity sparsity_out;
    mc_checkout checkout;
    mc_release release;
} mc_function;

/* The function whose five pointers start at p. */
static void mc_function_load(void *const *p, mc_function *f) {
    f->eval = (mc_eval)p[0];
    f->work = (mc_work)p[1];
    f->sparsity_out = (mc_sparsity)p[2];
    f->checkout = (mc_checkout)p[3];
    f->release = (mc_release)p[4];
}

/* Evaluate f on the arguments arg into the results res, with its work arrays iw and w;
 * nonzero when it fails. */
static int mc_evaluate(const mc_function *f, const double **arg, double **res, mc_int *iw,
                       double *w) {
    int mem = f->checkout();
    int flag = f->eval(arg, res, iw, w, mem);
    f->release(mem);
    return flag;
}

/* The number of nonzeros of a sparsity. */
static mc_int mc_nnz(const mc_int *sp) {
    if (sp[2] == 1) return sp[0] * sp[1]; /* dense */
    return sp[2 + sp[1]];
}

static mc_int mc_max(mc_int a, mc_int b) { return a > b ? a : b; }

/* Work space of functions called in turn on shared arrays: pointers (arguments and results),
 * integers and reals. */
typedef struct {
    mc_int n_arg, n_res, n_iw, n_w;
} mc_sizes;

/* The largest work space of the n functions fs. */
static mc_sizes mc_largest_work(const mc_function *const *fs, int n) {
    mc_sizes s = {0, 0, 0, 0};
    for (int k = 0; k < n; ++k) {
        mc_int a, r, i, w;
        fs[k]->work(&a, &r, &i, &w);
        s.n_arg = mc_max(s.n_arg, a);
        s.n_res = mc_max(s.n_res, r);
        s.n_iw = mc_max(s.n_iw, i);
        s.n_w = mc_max(s.n_w, w);
    }
    return s;
}

/* An output (nrow, ncol) dense column-major from its nonzeros nz. */
static void mc_dense(const mc_int *sp, const double *nz, double *dense) {
    mc_int nrow = sp[0], ncol = sp[1];
    if (sp[2] == 1) {
        memcpy(dense, nz, (size_t)(nrow * ncol) * sizeof(double));
        return;
    }
    memset(dense, 0, (size_t)(nrow * ncol) * sizeof(double));
    const mc_int *colind = sp + 2, *row = sp + 3 + ncol;
    for (mc_int j = 0; j < ncol; ++j)
        for (mc_int k = colind[j]; k < colind[j + 1]; ++k) dense[row[k] + j * nrow] = nz[k];
}

/* An output (nrow, ncol) dense row-major, as NumPy holds it, from its nonzeros nz. */
static void mc_dense_rows(const mc_int *sp, const double *nz, double *dense) {
    mc_int nrow = sp[0], ncol = sp[1];
    if (sp[2] == 1) {
        for (mc_int j = 0; j < ncol; ++j)
            for (mc_int i = 0; i < nrow; ++i) dense[i * ncol + j] = nz[i + j * nrow];
        return;
    }
    memset(dense, 0, (size_t)(nrow * ncol) * sizeof(double));
    const mc_int *colind = sp + 2, *row = sp + 3 + ncol;
    for (mc_int j = 0; j < ncol; ++j)
        for (mc_int k = colind[j]; k < colind[j + 1]; ++k) dense[row[k] * ncol + j] = nz[k];
}

#endif
