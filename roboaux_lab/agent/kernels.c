/* Fused LayerNorm -> affine -> ReLU, forward and backward, for the stacked blocks of
 * roboaux_lab/agent/gradients/backprop.py and the torch op of roboaux_lab/agent/fused.py (built and
 * loaded by roboaux_lab/agent/kernels.py).
 *
 * At width 64 the torch ops of one block (native_layer_norm, addcmul, relu; threshold_backward,
 * native_layer_norm_backward, mul, two sums) each stream the whole (N, B, D) tensor once; here
 * a row is read and written once per direction, while it sits in L1.
 *
 * Shapes: h, out, gy, dh are contiguous (N, B, D): N stacked members, B rows, D features; mean
 * and rstd (N, B); gamma and beta (N, 1, D) views with member stride gs / bs (floats); gradients
 * of gamma, beta and the linear bias are contiguous (N, 1, D), summed over the first `rows` rows.
 *
 * Determinism: row sums run in LANES fixed accumulators (vectorisable without reassociation)
 * and are reduced in a fixed order; every row and member is computed alike, so a member's bits
 * do not depend on N (packs equal solo runs) nor on the run.
 */
#include <math.h>
#include <string.h>

#define LANES 16 /* as two 8-float vectors: lo holds lanes 0-7, hi lanes 8-15 */
/* Rows per block. A row's moments are a chain of dependent steps (sum, divide, centred sum,
 * divide, sqrt), so one row at a time leaves the core waiting on their latency; a block's rows
 * take each step side by side, their chains independent. Each row's arithmetic is unchanged, so
 * are the bits (bench/kernels.py compares them with the one-row-at-a-time kernels). The backward
 * keeps four accumulators per row, hence a smaller block (8 would spill registers). */
#define FWD_BLOCK 8
#define BWD_BLOCK 4
#define INLINE static inline __attribute__((always_inline))
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wpsabi" /* no AVX: the vector helpers are inlined, no ABI to keep */
#endif

/* Lane j of a vector op is the scalar op on lane j (IEEE, no reassociation): the LANES
 * accumulators as vectors, so that a block's accumulators stay in registers (a float[8][16]
 * array of them was spilled to the stack). */
typedef float v8 __attribute__((vector_size(32)));
typedef float v4 __attribute__((vector_size(16)));
typedef int v8i __attribute__((vector_size(32)));
typedef float v8u __attribute__((vector_size(32), aligned(4), may_alias));

INLINE v8 ld(const float *p) { return *(const v8u *)p; }

/* the accumulators in a fixed order: s8[j] = a[j] + a[j + 8], s4[j] = s8[j] + s8[j + 4],
 * then (s4[0] + s4[2]) + (s4[1] + s4[3]) */
INLINE float lane_sum(v8 lo, v8 hi) {
    const v8 s8 = lo + hi;
    const v4 s4 = (v4){s8[0], s8[1], s8[2], s8[3]} + (v4){s8[4], s8[5], s8[6], s8[7]};
    return (s4[0] + s4[2]) + (s4[1] + s4[3]);
}

/* mean and 1 / sqrt(var + eps) of R rows x + r * d (biased variance, two passes, as LayerNorm) */
INLINE void block_moments(int R, const float *restrict x, long d, float eps, float *mean, float *rstd) {
    v8 lo[FWD_BLOCK], hi[FWD_BLOCK];
    float mu[FWD_BLOCK];
    for (int r = 0; r < R; r++) lo[r] = hi[r] = (v8){0};
    long i = 0;
    for (; i + LANES <= d; i += LANES)
        for (int r = 0; r < R; r++) {
            lo[r] += ld(x + r * d + i);
            hi[r] += ld(x + r * d + i + 8);
        }
    const long tail = i;
    for (int r = 0; r < R; r++) {
        float s = lane_sum(lo[r], hi[r]);
        for (i = tail; i < d; i++) s += x[r * d + i];
        mu[r] = s / (float)d;
        lo[r] = hi[r] = (v8){0};
    }
    for (i = 0; i + LANES <= d; i += LANES)
        for (int r = 0; r < R; r++) {
            const v8 cl = ld(x + r * d + i) - mu[r], ch = ld(x + r * d + i + 8) - mu[r];
            lo[r] += cl * cl;
            hi[r] += ch * ch;
        }
    for (int r = 0; r < R; r++) {
        float v = lane_sum(lo[r], hi[r]);
        for (i = tail; i < d; i++) {
            const float c = x[r * d + i] - mu[r];
            v += c * c;
        }
        mean[r] = mu[r];
        rstd[r] = 1.0f / sqrtf(v / (float)d + eps);
    }
}

INLINE void fwd_block(int R, long d, const float *restrict x, const float *restrict g,
                      const float *restrict be, float eps, float *restrict y, float *restrict mean,
                      float *restrict rstd) {
    block_moments(R, x, d, eps, mean, rstd);
    for (int r = 0; r < R; r++) {
        const float mu = mean[r], rs = rstd[r];
        for (long i = 0; i < d; i++) {
            const float v = (x[r * d + i] - mu) * rs * g[i] + be[i];
            y[r * d + i] = v < 0.0f ? 0.0f : v;
        }
    }
}

/* one member's b rows; inlined with d == 64 and with any d, so the common width unrolls fully */
INLINE void fwd_member(long b, long d, const float *restrict x, const float *restrict g,
                       const float *restrict be, float eps, float *restrict y, float *restrict mean,
                       float *restrict rstd) {
    long r = 0;
    for (; r + FWD_BLOCK <= b; r += FWD_BLOCK)
        fwd_block(FWD_BLOCK, d, x + r * d, g, be, eps, y + r * d, mean + r, rstd + r);
    for (; r < b; r++) fwd_block(1, d, x + r * d, g, be, eps, y + r * d, mean + r, rstd + r);
}

/* out = relu((h - mean) * rstd * gamma + beta); NaN propagates, as torch.relu */
void ln_relu_fwd(long n, long b, long d, const float *restrict h, const float *restrict gamma, long gs,
                 const float *restrict beta, long bs, float eps, float *restrict out,
                 float *restrict mean, float *restrict rstd) {
    for (long m = 0; m < n; m++) {
        const long o = m * b;
        if (d == 64)
            fwd_member(b, 64, h + o * d, gamma + m * gs, beta + m * bs, eps, out + o * d, mean + o, rstd + o);
        else
            fwd_member(b, d, h + o * d, gamma + m * gs, beta + m * bs, eps, out + o * d, mean + o, rstd + o);
    }
}

/* 8 lanes of the backward's row sums: gx = gh * gamma and gx * xhat, gh = gy [out > 0] */
INLINE void bwd_sums(const float *restrict gy, const float *restrict o, const float *restrict x,
                     const float *restrict g, float mu, float rs, v8 *a1, v8 *a2) {
    const v8 gh = (v8)((v8i)ld(gy) & (ld(o) > 0.0f)); /* o > 0 ? gy : +0.0f (all bits clear) */
    const v8 xh = (ld(x) - mu) * rs, gx = gh * ld(g);
    *a1 += gx;
    *a2 += gx * xh;
}

/* R rows' dh, and (acc) their terms added to dg, dbe, dbi row after row, as one row at a time did */
INLINE void bwd_block(int R, int acc, long d, const float *restrict gy, const float *restrict o,
                      const float *restrict x, const float *restrict mean, const float *restrict rstd,
                      const float *restrict g, float *restrict dx, float *restrict dg, float *restrict dbe,
                      float *restrict dbi) {
    v8 l1[BWD_BLOCK], h1[BWD_BLOCK], l2[BWD_BLOCK], h2[BWD_BLOCK];
    float m1[BWD_BLOCK], m2[BWD_BLOCK];
    for (int r = 0; r < R; r++) l1[r] = h1[r] = l2[r] = h2[r] = (v8){0};
    long i = 0;
    for (; i + LANES <= d; i += LANES)
        for (int r = 0; r < R; r++) {
            const long e = r * d + i;
            bwd_sums(gy + e, o + e, x + e, g + i, mean[r], rstd[r], &l1[r], &l2[r]);
            bwd_sums(gy + e + 8, o + e + 8, x + e + 8, g + i + 8, mean[r], rstd[r], &h1[r], &h2[r]);
        }
    const long tail = i;
    for (int r = 0; r < R; r++) {
        const float mu = mean[r], rs = rstd[r];
        float s1 = lane_sum(l1[r], h1[r]), s2 = lane_sum(l2[r], h2[r]);
        for (i = tail; i < d; i++) {
            const long k = r * d + i;
            const float gh = o[k] > 0.0f ? gy[k] : 0.0f, xh = (x[k] - mu) * rs, gx = gh * g[i];
            s1 += gx;
            s2 += gx * xh;
        }
        m1[r] = s1 / (float)d;
        m2[r] = s2 / (float)d;
    }
    /* gh * gamma again below, not the rounded gx of the sums: seen as the same product, the
     * compiler could reuse gx, and gh * gamma - m1 would no longer be one fused multiply-add */
    __asm__ volatile("" ::: "memory");
    for (int r = 0; r < R; r++) {
        const float mu = mean[r], rs = rstd[r];
        if (acc) {
            for (i = 0; i < d; i++) {
                const long k = r * d + i;
                const float gh = o[k] > 0.0f ? gy[k] : 0.0f, xh = (x[k] - mu) * rs;
                const float v = rs * (gh * g[i] - m1[r] - xh * m2[r]);
                dx[k] = v;
                dg[i] += gh * xh;
                dbe[i] += gh;
                dbi[i] += v;
            }
            /* the sums go through memory row after row, as in the one-row kernel (held in
             * registers instead, a sum of two NaNs may keep the other addend's payload) */
            __asm__ volatile("" ::: "memory");
        } else {
            for (i = 0; i < d; i++) {
                const long k = r * d + i;
                const float gh = o[k] > 0.0f ? gy[k] : 0.0f, xh = (x[k] - mu) * rs;
                dx[k] = rs * (gh * g[i] - m1[r] - xh * m2[r]);
            }
        }
    }
}

/* rows r0 .. r1 - 1 of one member (pointers at its row 0) */
INLINE void bwd_rows(long r0, long r1, int acc, long d, const float *restrict gy, const float *restrict o,
                     const float *restrict x, const float *restrict mean, const float *restrict rstd,
                     const float *restrict g, float *restrict dx, float *restrict dg, float *restrict dbe,
                     float *restrict dbi) {
    long r = r0;
    for (; r + BWD_BLOCK <= r1; r += BWD_BLOCK) {
        const long e = r * d;
        bwd_block(BWD_BLOCK, acc, d, gy + e, o + e, x + e, mean + r, rstd + r, g, dx + e, dg, dbe, dbi);
    }
    for (; r < r1; r++) {
        const long e = r * d;
        bwd_block(1, acc, d, gy + e, o + e, x + e, mean + r, rstd + r, g, dx + e, dg, dbe, dbi);
    }
}

INLINE void bwd_member(long b, long d, long rows, const float *restrict gy, const float *restrict o,
                       const float *restrict x, const float *restrict mean, const float *restrict rstd,
                       const float *restrict g, float *restrict dx, float *restrict dg, float *restrict dbe,
                       float *restrict dbi) {
    const long split = dg != 0 ? (rows < b ? rows : b) : 0; /* rows before it add to the sums */
    if (dg != 0) {
        memset(dg, 0, d * sizeof(float));
        memset(dbe, 0, d * sizeof(float));
        memset(dbi, 0, d * sizeof(float));
        bwd_rows(0, split, 1, d, gy, o, x, mean, rstd, g, dx, dg, dbe, dbi);
    }
    bwd_rows(split, b, 0, d, gy, o, x, mean, rstd, g, dx, 0, 0, 0);
}

/* dh = dL/dh from gy = dL/dout; dgamma, dbeta, dbias (NULL: not wanted) over the first `rows` rows.
 * With gh = gy [out > 0], gx = gh * gamma and xhat = (h - mean) * rstd:
 *   dh = rstd * (gx - mean_D(gx) - xhat * mean_D(gx * xhat)),
 *   dgamma = sum_rows gh * xhat,  dbeta = sum_rows gh,  dbias = sum_rows dh. */
void ln_relu_bwd(long n, long b, long d, long rows, const float *restrict gy, const float *restrict out,
                 const float *restrict h, const float *restrict mean, const float *restrict rstd,
                 const float *restrict gamma, long gs, float *restrict dh, float *restrict dgamma,
                 float *restrict dbeta, float *restrict dbias, long ps) {
    /* ps: the member stride of dgamma, dbeta and dbias (views into a flat gradient buffer) */
    const int params = dgamma != 0;
    for (long m = 0; m < n; m++) {
        const long o = m * b, e = o * d;
        const float *g = gamma + m * gs;
        float *dg = params ? dgamma + m * ps : 0, *dbe = params ? dbeta + m * ps : 0;
        float *dbi = params ? dbias + m * ps : 0;
        if (d == 64)
            bwd_member(b, 64, rows, gy + e, out + e, h + e, mean + o, rstd + o, g, dh + e, dg, dbe, dbi);
        else
            bwd_member(b, d, rows, gy + e, out + e, h + e, mean + o, rstd + o, g, dh + e, dg, dbe, dbi);
    }
}

/* out[r] = clip((rows[r] - mean[m]) * inv[m], -clip, clip), row r of member m = (r / per) % members:
 * the replay gather and the observation normalisation in one call (rows: each row's address;
 * mean NULL: a plain copy). The same float ops as normalise_ (sub, mul, clamp; NaN propagates),
 * so the same bits. The replay is far larger than the caches: rows are copied a block at a time
 * (memcpy keeps more cache misses in flight than an arithmetic loop), the rows GATHER_AHEAD on
 * prefetched into L2, and each block normalised in place while it sits in L1 (a random gather
 * from a 1.2 GB replay: 400 -> 225 us for Humanoid's 768 rows, against one fused loop). */
#define GATHER_BLOCK 8
#define GATHER_AHEAD 8
void gather_norm(long n, long d, const float *const *rows, long per, long members, const float *restrict mean,
                 const float *restrict inv, float clip, float *restrict out) {
    for (long r0 = 0; r0 < n; r0 += GATHER_BLOCK) {
        const long r1 = r0 + GATHER_BLOCK < n ? r0 + GATHER_BLOCK : n;
        for (long r = r0; r < r1; r++) {
            if (r + GATHER_AHEAD < n) {
                const char *p = (const char *)rows[r + GATHER_AHEAD];
                for (long k = 0; k < d * (long)sizeof(float); k += 64) __builtin_prefetch(p + k, 0, 1);
            }
            memcpy(out + r * d, rows[r], d * sizeof(float));
        }
        if (mean == 0) continue;
        for (long r = r0; r < r1; r++) {
            const long m = (r / per) % members;
            const float *mu = mean + m * d, *iv = inv + m * d;
            float *restrict y = out + r * d;
            for (long i = 0; i < d; i++) {
                float v = (y[i] - mu[i]) * iv[i];
                v = v < -clip ? -clip : v;
                y[i] = v > clip ? clip : v;
            }
        }
    }
}

/* out[m, i] = g[m, i] + f[m, i] * (coef[i] * scale[m]): the critic's L2 term added to its flat
 * gradient (rows of member strides gs, fs; out contiguous), as torch.addcmul(g, f, coef * scale)
 * computes it (coef * scale rounded, then one fused multiply-add), so the same bits. */
void l2_grad(long n, long w, const float *restrict g, long gs, const float *restrict f, long fs,
             const float *restrict coef, const float *restrict scale, float *restrict out) {
    for (long m = 0; m < n; m++) {
        const float *gm = g + m * gs, *fm = f + m * fs;
        float *o = out + m * w;
        const float s = scale[m];
        for (long i = 0; i < w; i++) o[i] = fmaf(fm[i], coef[i] * s, gm[i]);
    }
}
