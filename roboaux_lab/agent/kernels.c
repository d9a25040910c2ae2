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

#define LANES 16

static inline float lane_sum(const float *acc) {
    float s8[8], s4[4];
    for (int j = 0; j < 8; j++) s8[j] = acc[j] + acc[j + 8];
    for (int j = 0; j < 4; j++) s4[j] = s8[j] + s8[j + 4];
    return (s4[0] + s4[2]) + (s4[1] + s4[3]);
}

/* mean and 1 / sqrt(var + eps) of one row (biased variance, two passes, as LayerNorm) */
static inline void row_moments(const float *restrict x, long d, float eps, float *mean, float *rstd) {
    float acc[LANES] = {0};
    long i = 0;
    for (; i + LANES <= d; i += LANES)
        for (int j = 0; j < LANES; j++) acc[j] += x[i + j];
    float s = lane_sum(acc);
    for (; i < d; i++) s += x[i];
    const float mu = s / (float)d;
    float acc2[LANES] = {0};
    for (i = 0; i + LANES <= d; i += LANES)
        for (int j = 0; j < LANES; j++) {
            const float c = x[i + j] - mu;
            acc2[j] += c * c;
        }
    float v = lane_sum(acc2);
    for (; i < d; i++) {
        const float c = x[i] - mu;
        v += c * c;
    }
    *mean = mu;
    *rstd = 1.0f / sqrtf(v / (float)d + eps);
}

/* out = relu((h - mean) * rstd * gamma + beta); NaN propagates, as torch.relu */
void ln_relu_fwd(long n, long b, long d, const float *restrict h, const float *restrict gamma, long gs,
                 const float *restrict beta, long bs, float eps, float *restrict out,
                 float *restrict mean, float *restrict rstd) {
    for (long m = 0; m < n; m++) {
        const float *g = gamma + m * gs, *be = beta + m * bs;
        for (long r = 0; r < b; r++) {
            const long row = m * b + r;
            const float *x = h + row * d;
            float *y = out + row * d;
            float mu, rs;
            row_moments(x, d, eps, &mu, &rs);
            mean[row] = mu;
            rstd[row] = rs;
            for (long i = 0; i < d; i++) {
                const float v = (x[i] - mu) * rs * g[i] + be[i];
                y[i] = v < 0.0f ? 0.0f : v;
            }
        }
    }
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
        const float *g = gamma + m * gs;
        float *dg = params ? dgamma + m * ps : 0, *dbe = params ? dbeta + m * ps : 0;
        float *dbi = params ? dbias + m * ps : 0;
        if (params) {
            memset(dg, 0, d * sizeof(float));
            memset(dbe, 0, d * sizeof(float));
            memset(dbi, 0, d * sizeof(float));
        }
        for (long r = 0; r < b; r++) {
            const long row = m * b + r;
            const float *x = h + row * d, *o = out + row * d, *gyr = gy + row * d;
            float *dx = dh + row * d;
            const float mu = mean[row], rs = rstd[row];
            const int acc = params && r < rows;
            float a1[LANES] = {0}, a2[LANES] = {0};
            long i = 0;
            for (; i + LANES <= d; i += LANES)
                for (int j = 0; j < LANES; j++) {
                    const long k = i + j;
                    const float gh = o[k] > 0.0f ? gyr[k] : 0.0f, xh = (x[k] - mu) * rs, gx = gh * g[k];
                    a1[j] += gx;
                    a2[j] += gx * xh;
                }
            float s1 = lane_sum(a1), s2 = lane_sum(a2);
            for (; i < d; i++) {
                const float gh = o[i] > 0.0f ? gyr[i] : 0.0f, xh = (x[i] - mu) * rs, gx = gh * g[i];
                s1 += gx;
                s2 += gx * xh;
            }
            const float m1 = s1 / (float)d, m2 = s2 / (float)d;
            if (acc) {
                for (i = 0; i < d; i++) {
                    const float gh = o[i] > 0.0f ? gyr[i] : 0.0f, xh = (x[i] - mu) * rs;
                    const float v = rs * (gh * g[i] - m1 - xh * m2);
                    dx[i] = v;
                    dg[i] += gh * xh;
                    dbe[i] += gh;
                    dbi[i] += v;
                }
            } else {
                for (i = 0; i < d; i++) {
                    const float gh = o[i] > 0.0f ? gyr[i] : 0.0f, xh = (x[i] - mu) * rs;
                    dx[i] = rs * (gh * g[i] - m1 - xh * m2);
                }
            }
        }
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
