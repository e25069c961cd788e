/*
 * Row kernels of dolfinx_pdcuf, compiled on first use by dolfinx_pdcuf.native (one library
 * per index type: IDX is int32_t or int64_t, given with -DIDX=...).
 *
 * gather_rows: selected rows of a CSR matrix K, their columns renumbered through a map
 * (entries whose map is negative are dropped), each row merged with the same rows of up to two
 * CSR matrices A and B of additions (already in the new numbering); the result either in one
 * CSR stream or split as PETSc's MPIAIJ holds a rank's rows (the diagonal block in local
 * columns, the off-diagonal block in global ones).
 *
 * K's rows must be sorted and the map increasing on the columns it keeps, A's and B's rows
 * sorted: every output row is then sorted, and entries in the same column are summed. One
 * pass over the arrays, no temporaries; the caller gives output arrays large enough for every
 * kept entry (the lengths of the selected rows plus the additions' entries).
 */
#include <stdint.h>

#ifndef IDX
#error "compile with -DIDX=int32_t or -DIDX=int64_t"
#endif

/*
 * n_out          rows to write; sel[r] is the row of K that output row r reads (NULL: row r)
 * kp, kj, kv     K (CSR)
 * cmap           new column of each column of K, negative to drop it (NULL: the same column)
 * ap, aj, av     the first additions, n_out rows (NULL: none)
 * bp, bj, bv     the second additions, n_out rows (NULL: none)
 * drop_zeros     drop entries whose value (after the sum) is exactly zero
 * petsc, lo, hi  split: the PETSc index of each new column and this rank's range [lo, hi)
 *                (petsc NULL: no split; everything goes to the first stream, new columns)
 * dcnt, dv, dj   first stream (the diagonal block, columns petsc - lo): entries per row, values, columns
 * ocnt, ov, oj   second stream (the off-diagonal block, columns petsc); unused without a split
 * n_off          out: entries written to the second stream
 * returns        entries written to the first stream
 */
int64_t gather_rows(int64_t n_out, const int64_t *sel,
                    const IDX *kp, const IDX *kj, const double *kv,
                    const IDX *cmap,
                    const IDX *ap, const IDX *aj, const double *av,
                    const IDX *bp, const IDX *bj, const double *bv,
                    int drop_zeros,
                    const IDX *petsc, int64_t lo, int64_t hi,
                    int64_t *dcnt, double *dv, IDX *dj,
                    int64_t *ocnt, double *ov, IDX *oj, int64_t *n_off)
{
    int64_t nd = 0, no = 0;
    for (int64_t r = 0; r < n_out; ++r) {
        const int64_t row = sel ? sel[r] : r;
        int64_t p = kp[row];
        const int64_t pe = kp[row + 1];
        int64_t q = ap ? (int64_t)ap[r] : 0, t = bp ? (int64_t)bp[r] : 0;
        const int64_t qe = ap ? (int64_t)ap[r + 1] : 0, te = bp ? (int64_t)bp[r + 1] : 0;
        const int64_t d0 = nd, o0 = no;
        int64_t ck = -1; /* the new column of K's entry p (-1: not found yet) */
        for (;;) {
            while (p < pe && ck < 0) { /* the next kept entry of K */
                const int64_t m = cmap ? (int64_t)cmap[kj[p]] : (int64_t)kj[p];
                if (m >= 0 && !(drop_zeros && kv[p] == 0.0))
                    ck = m;
                else
                    ++p;
            }
            /* the smallest column among the three heads; the sum of the heads in it */
            int64_t c = INT64_MAX;
            if (ck >= 0) c = ck;
            if (q < qe && (int64_t)aj[q] < c) c = aj[q];
            if (t < te && (int64_t)bj[t] < c) c = bj[t];
            if (c == INT64_MAX)
                break;
            double v = 0.0; /* summed as K + (A + B) */
            if (q < qe && (int64_t)aj[q] == c) v += av[q++];
            if (t < te && (int64_t)bj[t] == c) v += bv[t++];
            if (ck == c) { v = kv[p++] + v; ck = -1; }
            if (drop_zeros && v == 0.0)
                continue;
            if (petsc) {
                const int64_t g = petsc[c];
                if (g >= lo && g < hi) {
                    dv[nd] = v; dj[nd++] = (IDX)(g - lo);
                } else {
                    ov[no] = v; oj[no++] = (IDX)g;
                }
            } else {
                dv[nd] = v; dj[nd++] = (IDX)c;
            }
        }
        dcnt[r] = nd - d0;
        if (ocnt)
            ocnt[r] = no - o0;
    }
    if (n_off)
        *n_off = no;
    return nd;
}
