/*
 * Row kernels of dolfinx_pdcuf, compiled on first use by dolfinx_pdcuf.native (one library
 * per index type: IDX is int32_t or int64_t, given with -DIDX=...). C99 with one GCC/Clang
 * builtin (__builtin_ctzll).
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
 *
 * With a split and tri set, the rows of a symmetric matrix give their upper triangle instead,
 * in two streams: its entries in this rank's columns (columns >= the row's own PETSc index
 * lo + r, written as local columns, PETSc index - lo: the diagonal block of an MPISBAIJ) and
 * those in other ranks' columns (PETSc indices: its off-diagonal part). The strict lower
 * triangle is not written (each of its entries is another row's upper one); the row sums of
 * |a| count it. The first stream is sorted; the second is sorted on one or two ranks (on more,
 * per other rank).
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
 * r0             with tri: output row r is the row of PETSc index lo + r0 + r (the rows are
 *                written in pieces, r0 the first row of this one)
 * tri            the upper triangle (tri != 0; needs petsc): the first stream is its diagonal
 *                block, the third (xcnt, xv, xj) its entries in other ranks' columns; the
 *                second stream is not used
 * xcnt, xv, xj   with tri: the third stream (columns petsc)
 * asum           out, per row, the sum of the absolute values written (NULL: not wanted)
 * dcnt, dv, dj   first stream (the diagonal block, columns petsc - lo): entries per row, values, columns
 * ocnt, ov, oj   second stream (the off-diagonal block, columns petsc); unused without a split
 *                and with tri
 * n_off          out: entries written to the second stream
 * returns        entries written to the first stream
 */
int64_t gather_rows(int64_t n_out, const int64_t *sel,
                    const IDX *kp, const IDX *kj, const double *kv,
                    const IDX *cmap,
                    const IDX *ap, const IDX *aj, const double *av,
                    const IDX *bp, const IDX *bj, const double *bv,
                    int drop_zeros,
                    const IDX *petsc, int64_t lo, int64_t hi, int64_t r0,
                    int tri, int64_t *xcnt, double *xv, IDX *xj, double *asum,
                    int64_t *dcnt, double *dv, IDX *dj,
                    int64_t *ocnt, double *ov, IDX *oj, int64_t *n_off)
{
    int64_t nd = 0, no = 0, nx = 0;
    for (int64_t r = 0; r < n_out; ++r) {
        const int64_t row = sel ? sel[r] : r;
        int64_t p = kp[row];
        const int64_t pe = kp[row + 1];
        int64_t q = ap ? (int64_t)ap[r] : 0, t = bp ? (int64_t)bp[r] : 0;
        const int64_t qe = ap ? (int64_t)ap[r + 1] : 0, te = bp ? (int64_t)bp[r + 1] : 0;
        const int64_t d0 = nd, o0 = no, x0 = nx, own = lo + r0 + r;
        double sa = 0.0; /* the row's sum of |v| */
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
            sa += v < 0.0 ? -v : v;
            if (tri) {
                const int64_t g = petsc[c];
                if (g < own) {
                    /* the strict lower triangle: not stored */
                } else if (g < hi) {
                    dv[nd] = v; dj[nd++] = (IDX)(g - lo);
                } else {
                    xv[nx] = v; xj[nx++] = (IDX)g;
                }
            } else if (petsc) {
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
        if (xcnt)
            xcnt[r] = nx - x0;
        if (asum)
            asum[r] = sa;
        dcnt[r] = nd - d0;
        if (ocnt)
            ocnt[r] = no - o0;
    }
    if (n_off)
        *n_off = no;
    return nd;
}

/*
 * galerkin_rows: rows [r0, r1) of C = R (A1 P1 + A2 P2 + A3 P1), the Galerkin product of a
 * multigrid level (R = P^T; the second pair is a rank's off-diagonal block and the prolongation
 * rows of its columns, or with the same P another part of a symmetric A, as is the third; NULL
 * if none). A1's column c is P1's row c + a1off (a rank's diagonal block in local columns).
 * Row i of R A_k is summed first, in a dense accumulator over P_k's rows (the same products as
 * scipy's (R A) P, without holding R A), then each of its entries times its row of P_k into a
 * dense accumulator over C's columns, whose touched columns
 * are bits of a bitmap read in order: each row of C is written sorted, exact zeros dropped.
 * Stops early when the next row might not fit in the capacity cap of the output arrays:
 * returns the first row not written (r1 when all are), the entries written in *n_out.
 *
 * rp, rj, rv       R (CSR, coarse rows x fine columns)
 * a1p, a1j, a1v    A1 (CSR, fine rows x the rows of P1)
 * p1p, p1j, p1v    P1 (CSR, coarse columns)
 * a1off            the row of P1 of A1's column 0 (A2's and A3's columns are P's rows)
 * a2*, p2*         the second pair (NULL: none)
 * a3*              the third matrix, with P1 (NULL: none; needs P2 = P1)
 * n_cols           columns of C
 * facc1, fmark1, flist1   workspace over P1's rows: doubles, zeroed bytes, indices
 * facc2, fmark2, flist2   the same over P2's rows (unused without a second pair, and when P2
 *                  is P1: A2 and A3 are then summed into A1's accumulator, over the same rows)
 * acc, bits        workspace over C's columns: doubles, (n_cols + 63) / 64 zeroed words
 * cnt, ov, oj      output: entries per row (indexed from r0), values, columns; cap entries room
 */
static int64_t ra_row(const IDX *rp, const IDX *rj, const double *rv, int64_t i,
                      const IDX *ap, const IDX *aj, const double *av, int64_t off,
                      double *facc, unsigned char *fmark, IDX *flist, int64_t nf)
{
    for (int64_t s = rp[i]; s < rp[i + 1]; ++s) {
        const int64_t f = rj[s];
        const double r = rv[s];
        for (int64_t q = ap[f]; q < ap[f + 1]; ++q) {
            const int64_t g = aj[q] + off;
            if (!fmark[g]) {
                fmark[g] = 1;
                facc[g] = 0.0;
                flist[nf++] = (IDX)g;
            }
            facc[g] += r * av[q];
        }
    }
    return nf;
}

static void times_p(int64_t nf, const double *facc, unsigned char *fmark, const IDX *flist,
                    const IDX *pp, const IDX *pj, const double *pv,
                    double *acc, uint64_t *bits, int64_t *lo, int64_t *hi)
{
    for (int64_t k = 0; k < nf; ++k) {
        const int64_t g = flist[k];
        const double v = facc[g];
        fmark[g] = 0;
        for (int64_t t = pp[g]; t < pp[g + 1]; ++t) {
            const int64_t j = pj[t];
            const uint64_t m = (uint64_t)1 << (j & 63);
            if (!(bits[j >> 6] & m)) {
                bits[j >> 6] |= m;
                acc[j] = 0.0;
                if (j < *lo) *lo = j;
                if (j > *hi) *hi = j;
            }
            acc[j] += v * pv[t];
        }
    }
}

int64_t galerkin_rows(int64_t r0, int64_t r1,
                      const IDX *rp, const IDX *rj, const double *rv,
                      const IDX *a1p, const IDX *a1j, const double *a1v, int64_t a1off,
                      const IDX *p1p, const IDX *p1j, const double *p1v,
                      const IDX *a2p, const IDX *a2j, const double *a2v,
                      const IDX *p2p, const IDX *p2j, const double *p2v,
                      const IDX *a3p, const IDX *a3j, const double *a3v,
                      int64_t n_cols,
                      double *facc1, unsigned char *fmark1, IDX *flist1,
                      double *facc2, unsigned char *fmark2, IDX *flist2,
                      double *acc, uint64_t *bits,
                      int64_t *cnt, double *ov, IDX *oj, int64_t cap, int64_t *n_out)
{
    int64_t n = 0, i;
    for (i = r0; i < r1; ++i) {
        if (cap - n < n_cols) /* a row holds at most n_cols entries */
            break;
        int64_t lo = n_cols, hi = -1;
        int64_t nf = ra_row(rp, rj, rv, i, a1p, a1j, a1v, a1off, facc1, fmark1, flist1, 0);
        if (a2p && p2p == p1p) { /* one P: A1 + A2 (+ A3) summed in one accumulator */
            nf = ra_row(rp, rj, rv, i, a2p, a2j, a2v, 0, facc1, fmark1, flist1, nf);
            if (a3p)
                nf = ra_row(rp, rj, rv, i, a3p, a3j, a3v, 0, facc1, fmark1, flist1, nf);
            times_p(nf, facc1, fmark1, flist1, p1p, p1j, p1v, acc, bits, &lo, &hi);
        } else {
            times_p(nf, facc1, fmark1, flist1, p1p, p1j, p1v, acc, bits, &lo, &hi);
            if (a2p) {
                nf = ra_row(rp, rj, rv, i, a2p, a2j, a2v, 0, facc2, fmark2, flist2, 0);
                times_p(nf, facc2, fmark2, flist2, p2p, p2j, p2v, acc, bits, &lo, &hi);
            }
        }
        const int64_t n0 = n;
        if (hi >= 0) {
            for (int64_t w = lo >> 6; w <= (hi >> 6); ++w) {
                uint64_t word = bits[w];
                bits[w] = 0;
                while (word) {
                    const int64_t j = (w << 6) + __builtin_ctzll(word);
                    word &= word - 1;
                    if (acc[j] != 0.0) {
                        ov[n] = acc[j];
                        oj[n++] = (IDX)j;
                    }
                }
            }
        }
        cnt[i - r0] = n - n0;
    }
    *n_out = n;
    return i;
}

/*
 * stencil_fill: the scalar rows of K^PD of particles whose 3 rows are a copy of a row template
 * (peridynamics.stiffness.StencilRows.fill): the template's values as they are, its columns
 * (3 (j - i) + d, relative to the particle) shifted by 3 part[s] + col_offset. One pass over
 * the output, no temporaries.
 *
 * n               particles
 * tid             the template of each particle (negative: not written here)
 * part            the particle index of each
 * start           the scalar rows' pointer (3 n + 1): particle s's entries from start[3 s]
 * toff            each template's first entry in tv, tj (n_templates + 1)
 * tv, tj          the templates' values and relative columns, concatenated
 * col_offset      added to every column
 * data, indices   output (start[3 n] entries)
 * returns         the entries written
 */
int64_t stencil_fill(int64_t n, const int64_t *tid, const int32_t *part, const int64_t *start,
                     const int64_t *toff, const double *tv, const int32_t *tj, int64_t col_offset,
                     double *data, IDX *indices)
{
    int64_t written = 0;
    for (int64_t s = 0; s < n; ++s) {
        const int64_t t = tid[s];
        if (t < 0)
            continue;
        const int64_t q0 = toff[t], len = toff[t + 1] - q0, o = start[3 * s];
        const int64_t shift = 3 * (int64_t)part[s] + col_offset;
        double *dv = data + o;
        IDX *dj = indices + o;
        const double *sv = tv + q0;
        const int32_t *sj = tj + q0;
        for (int64_t k = 0; k < len; ++k) {
            dv[k] = sv[k];
            dj[k] = (IDX)(sj[k] + shift);
        }
        written += len;
    }
    return written;
}

/*
 * pattern_ids: the template of each row's neighbour pattern (the stencil assembly's row templates,
 * peridynamics.stiffness._RowTemplates.ids) in one pass: the pattern formed, hashed, looked up
 * among the known ones and compared in full. An entry k of row r (particle p = i32[r]) is kept
 * where tbl[r, k] >= 0 and, with mark, not in the same dropped set as p (mark[p] >= 0, k != zero,
 * mark[tbl[r, k]] == mark[p]); the pattern is tbl[r, k] - p where kept and INT32_MIN where not,
 * its hash sum_k pattern[k] * mult[k] in wrapping 32-bit arithmetic.
 *
 * mark       the dropped set of each particle (-1: none; n_mark of them), or NULL
 * keys       the known patterns' hashes (n_keys, sorted, distinct) and key_ids their templates
 * rel        the templates' patterns (rows of n_off)
 * pat        workspace of n_off
 * ids        out: the template of each row; -1 where its hash is unknown or its pattern differs
 * keys_out   out: the hash of each row (NULL: not wanted)
 * returns    the rows set to -1; -1 if a particle or a neighbour has no entry in mark (nothing
 *            is read outside it)
 */
int64_t pattern_ids(int64_t n, int64_t n_off, const int32_t *tbl, const int32_t *i32, const int32_t *mark,
                    int64_t n_mark, int64_t zero, const int32_t *mult, int64_t n_keys, const int32_t *keys,
                    const int64_t *key_ids, const int32_t *rel, int32_t *pat, int64_t *ids, int32_t *keys_out)
{
    int64_t missed = 0;
    for (int64_t r = 0; r < n; ++r) {
        const int32_t *t = tbl + r * n_off;
        const int32_t p = i32[r];
        if (mark && (p < 0 || p >= n_mark))
            return -1;
        const int32_t lp = mark ? mark[p] : -1;
        uint32_t h = 0;
        if (lp < 0) { /* no dropped bond: kept where the table has a neighbour (a loop the compiler vectorises) */
            for (int64_t k = 0; k < n_off; ++k) {
                const int32_t j = t[k];
                const int32_t v = j >= 0 ? (int32_t)(j - p) : INT32_MIN;
                pat[k] = v;
                h += (uint32_t)v * (uint32_t)mult[k];
            }
        } else {
            for (int64_t k = 0; k < n_off; ++k) {
                const int32_t j = t[k];
                if (j >= n_mark)
                    return -1;
                const int kept = j >= 0 && !(k != zero && mark[j] == lp);
                const int32_t v = kept ? (int32_t)(j - p) : INT32_MIN;
                pat[k] = v;
                h += (uint32_t)v * (uint32_t)mult[k];
            }
        }
        const int32_t key = (int32_t)h;
        if (keys_out)
            keys_out[r] = key;
        int64_t lo = 0, hi = n_keys; /* the first known key >= key */
        while (lo < hi) {
            const int64_t mid = lo + (hi - lo) / 2;
            if (keys[mid] < key)
                lo = mid + 1;
            else
                hi = mid;
        }
        int64_t id = -1;
        if (lo < n_keys && keys[lo] == key) {
            const int32_t *q = rel + key_ids[lo] * n_off;
            int32_t diff = 0; /* the whole comparison, without an early exit (vectorised) */
            for (int64_t k = 0; k < n_off; ++k)
                diff |= q[k] ^ pat[k];
            if (!diff)
                id = key_ids[lo];
        }
        ids[r] = id;
        missed += id < 0;
    }
    return missed;
}

/*
 * triangle_split: the two halves of C1 that the upper triangle of C1 + C1^T reads (the Galerkin
 * product of a symmetric operator from its upper triangle): its entries (r, c) with
 * key[c] >= key[r] stay in C1, compacted in place (its upper half, the diagonal included), and
 * those with key[c] <= key[r] are written transposed (the diagonal included once more): row
 * pos[c] of T holds C1[r, c] in column r, rows of T in increasing r (sorted when C1's rows are
 * read in order, which they are). Two passes over C1, no temporaries but T.
 *
 * n_rows          rows of C1
 * cp, cj, cv      C1 (CSR), compacted in place: cp is rewritten (its new row pointer)
 * key             the order of the rows and columns (PETSc index of each natural one)
 * pos             the row of T of each column of C1 (NULL: the column itself)
 * n_t             rows of T
 * tp              out: T's row pointer (n_t + 1, zeroed by the caller)
 * tj, tv          out: T's columns (C1's rows) and values
 * returns         the entries kept in C1
 */
int64_t triangle_split(int64_t n_rows, IDX *cp, IDX *cj, double *cv, const IDX *key, const IDX *pos,
                       int64_t n_t, IDX *tp, IDX *tj, double *tv)
{
    for (int64_t r = 0; r < n_rows; ++r) {
        const IDX kr = key[r];
        for (int64_t q = cp[r]; q < cp[r + 1]; ++q) {
            const IDX c = cj[q];
            if (key[c] <= kr)
                ++tp[(pos ? pos[c] : c) + 1];
        }
    }
    for (int64_t i = 0; i < n_t; ++i)
        tp[i + 1] += tp[i];
    int64_t w = 0;
    int64_t start = cp[0];
    for (int64_t r = 0; r < n_rows; ++r) {
        const IDX kr = key[r];
        const int64_t end = cp[r + 1];
        for (int64_t q = start; q < end; ++q) {
            const IDX c = cj[q];
            const double v = cv[q];
            if (key[c] <= kr) {
                const int64_t t = (pos ? pos[c] : c);
                const int64_t at = tp[t]++;
                tj[at] = (IDX)r;
                tv[at] = v;
            }
            if (key[c] >= kr) {
                cj[w] = c;
                cv[w++] = v;
            }
        }
        start = end;
        cp[r + 1] = (IDX)w;
    }
    /* tp[t] now holds the end of row t: shift back to the starts */
    for (int64_t i = n_t; i > 0; --i)
        tp[i] = tp[i - 1];
    tp[0] = 0;
    return w;
}

/*
 * grid_rows: rows of a grid zone's neighbour table from its padded index map (peridynamics.bonds:
 * the table is not stored). Row r holds map[lin[r] + shifts[k]] for every offset k: the particle at
 * that grid point, -1 where there is none. The padding keeps every index inside the map (checked
 * by the caller on lin and shifts).
 *
 * returns    the rows written (n)
 */
int64_t grid_rows(int64_t n, int64_t n_off, const int64_t *lin, const int64_t *shifts, const int32_t *map,
                  int32_t *out)
{
    for (int64_t r = 0; r < n; ++r) {
        const int32_t *m = map + lin[r];
        int32_t *o = out + r * n_off;
        for (int64_t k = 0; k < n_off; ++k)
            o[k] = m[shifts[k]];
    }
    return n;
}
