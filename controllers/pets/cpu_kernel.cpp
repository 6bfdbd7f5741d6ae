// The PETS planner's reward on CPU in one pass: for NB = 16 candidate action sequences at a
// time, every member's network at every horizon step (h ≤ 2), the predicted residual
// images r̂ and the reward −Σ_h ‖mask·r̂_{t+h}‖², averaged over the members.
//
// Layout: an image plane is (H + 2) × (W + 2) pixels with a zero border (the convolutions'
// zero padding), each pixel the NB candidates' values (64 bytes), one candidate a lane: no sum
// runs across lanes, so the rewards are the same bits at every width. The arithmetic runs on
// vectors of the machine's width (LANES: 16 floats with AVX-512, 8 with AVX, else 4), a pixel
// being SUB = NB / LANES of them, so every multiply-add of a 3 × 3 convolution is one native
// FMA with a broadcast weight (a 64-byte generic vector on an AVX2 machine is lowered through
// the stack, about 17× slower). A tile of XB pixels of one row keeps CO × XB accumulators in
// registers (32 vector registers with AVX-512, 16 without: the tiles below fit them); each
// loaded input vector serves CO outputs and each weight XB pixels (oneDNN's grouped
// convolution of 8 maps leaves most lanes idle).
//
// Compile-time: HIDDEN maps, SKIP (the linear-skip map after them), CHANGE (the mean is of
// r̂_{t+1} − r̂_t). Weights are laid out (member, input channel, 3, 3, output channel).
#include <cstddef>
#include <cstdlib>
#include <cstring>
#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

#ifndef HIDDEN
#define HIDDEN 8
#endif
#ifndef SKIP
#define SKIP 1
#endif
#ifndef CHANGE
#define CHANGE 1
#endif

namespace {

constexpr int NB = 16;
constexpr int WIDTH = HIDDEN + SKIP;
#ifndef LANES  // floats a vector: the machine's widest (the tests set others)
#if defined(__AVX512F__)
#define LANES 16
#elif defined(__AVX__)
#define LANES 8
#else
#define LANES 4
#endif
#endif
static_assert(LANES == 4 || LANES == 8 || LANES == 16, "LANES is 4, 8 or 16");
// pixels a tile, per layer: 18, 24 and 8 accumulators of AVX-512's 32 registers; 9, 8 and 4 of 16
constexpr int XB_FIRST = LANES == 16 ? 2 : 1, XB_HIDDEN = LANES == 16 ? 3 : 1, XB_MEAN = LANES == 16 ? 8 : 4;
constexpr int SUB = NB / LANES;  // vectors per pixel
typedef float vec __attribute__((vector_size(LANES * sizeof(float))));

// w · b + c in every lane with one rounding (w a weight, broadcast: AVX-512 reads it from memory
// into the instruction), so each lane computes the same bits at every vector width. The kernel
// is built with -ffp-contract=off: the compiler then fuses no other multiply-add, because which
// ones it fuses differs between widths (1 ulp of the reward, measured: docs/notes/2026-12-24-pets-kernel-width-independent.md).
inline vec fmadd(const float *w, vec b, vec c) {
#if LANES == 16 && defined(__AVX512F__)
    return (vec)_mm512_fmadd_ps(_mm512_set1_ps(*w), (__m512)b, (__m512)c);
#elif LANES == 8 && defined(__FMA__)
    return (vec)_mm256_fmadd_ps(_mm256_set1_ps(*w), (__m256)b, (__m256)c);
#elif LANES == 4 && defined(__FMA__)
    return (vec)_mm_fmadd_ps(_mm_set1_ps(*w), (__m128)b, (__m128)c);
#else  // a width the machine lacks (the tests build every width) or no FMA: fused lane by lane
    vec out;
    for (int i = 0; i < LANES; i++) out[i] = __builtin_fmaf(*w, b[i], c[i]);
    return out;
#endif
}

struct Planes {  // one candidate block's images, each (H + 2) × (W + 2) pixels of SUB vectors
    int h, w;
    vec *data;
    Planes(int h_, int w_, int n) : h(h_), w(w_) {
        std::size_t bytes = sizeof(vec) * plane() * n;
        data = static_cast<vec *>(std::aligned_alloc(sizeof(float) * NB, bytes));
        std::memset(data, 0, bytes);
    }
    ~Planes() { std::free(data); }
    std::size_t plane() const { return std::size_t(h + 2) * (w + 2) * SUB; }  // in vectors
    vec *operator[](int i) const { return data + i * plane(); }
};

// out[co] at the interior = init[co] + Σ_ci Σ_taps w[ci][dy][dx][co] · in[ci], for vector s
// of the XB pixels from column x of row y; LeakyReLU on co < n_leaky. init[co][pixel · stride]:
// a per-pixel map (stride 1) or a bias (stride 0).
template <int CO, int XB>
inline void conv_tile(const vec *const *in, int ci_n, const float *w, const float *const *init, int stride,
                      vec *const *out, int n_leaky, float slope, int y, int x, int wd, int s) {
    const int wp = wd + 2;
    vec acc[CO][XB];
    for (int co = 0; co < CO; co++)
        for (int j = 0; j < XB; j++) acc[co][j] = vec{} + init[co][(y * wd + x + j) * stride];
    for (int ci = 0; ci < ci_n; ci++)
        for (int dy = 0; dy < 3; dy++) {
            const vec *row = in[ci] + (std::size_t(y + dy) * wp + x) * SUB + s;
            vec v[XB + 2];
            for (int j = 0; j < XB + 2; j++) v[j] = row[j * SUB];
            for (int dx = 0; dx < 3; dx++) {
                const float *wk = w + ((ci * 3 + dy) * 3 + dx) * CO;
                for (int co = 0; co < CO; co++)
                    for (int j = 0; j < XB; j++) acc[co][j] = fmadd(wk + co, v[j + dx], acc[co][j]);
            }
        }
    for (int co = 0; co < CO; co++)
        for (int j = 0; j < XB; j++) {
            vec a = acc[co][j];
            if (co < n_leaky) a = a > 0 ? a : a * slope;
            out[co][(std::size_t(y + 1) * wp + x + 1 + j) * SUB + s] = a;
        }
}

template <int CO, int XB>
void conv(const vec *const *in, int ci_n, const float *w, const float *const *init, int stride,
          vec *const *out, int n_leaky, float slope, int h, int wd) {
    for (int y = 0; y < h; y++) {
        int x = 0;
        for (; x + XB <= wd; x += XB)
            for (int s = 0; s < SUB; s++) conv_tile<CO, XB>(in, ci_n, w, init, stride, out, n_leaky, slope, y, x, wd, s);
        for (; x < wd; x++)
            for (int s = 0; s < SUB; s++) conv_tile<CO, 1>(in, ci_n, w, init, stride, out, n_leaky, slope, y, x, wd, s);
    }
}

}  // namespace

// Rewards (blocks × NB) of candidate blocks [blk0, blk1). actions: (blocks, T, H + 2, W + 2, NB)
// normalised action images with a zero border. Per member e: shared_k (E, WIDTH, H, W) the
// first layer's pre-activation of the state's channels at step k (bias included); w_step1
// (E, 1, 3, 3, WIDTH) the action channel's weights; w_step2 (E, 3, 3, 3, WIDTH) those of
// a_t (the command's and the increment's channels combined), r̂_{t+1} and a_{t+1}; w2
// (E, HIDDEN, 3, 3, HIDDEN), b2 (E, HIDDEN); w3 (E, HIDDEN, 3, 3, 1), b3 (E) the mean's.
// r_t, mask (H, W).
extern "C" void pets_reward(const float *actions, int blk0, int blk1, int horizon, int members, int h, int wd,
                            const float *shared0, const float *shared1, const float *w_step1, const float *w_step2,
                            const float *w2, const float *b2, const float *w3, const float *b3, const float *r_t,
                            const float *mask, float slope, float *reward) {
    const std::size_t hw = std::size_t(h) * wd, plane = std::size_t(h + 2) * (wd + 2) * SUB;  // in vectors
    Planes h1(h, wd, HIDDEN + SKIP), h2(h, wd, HIDDEN), mean(h, wd, 1), rhat(h, wd, 1);
    vec *first_out[WIDTH], *hidden_in[HIDDEN], *hidden_out[HIDDEN];
    for (int c = 0; c < WIDTH; c++) first_out[c] = h1[c];  // the skip map, if any, after the hidden ones
    for (int c = 0; c < HIDDEN; c++) hidden_in[c] = h1[c], hidden_out[c] = h2[c];
    vec *mean_out[1] = {mean[0]};
    const float *init[WIDTH];
    for (int blk = blk0; blk < blk1; blk++) {
        const vec *act = reinterpret_cast<const vec *>(actions) + std::size_t(blk) * horizon * plane;
        vec total[SUB] = {};
        for (int e = 0; e < members; e++) {
            for (int k = 0; k < horizon; k++) {
                const float *shared = (k ? shared1 : shared0) + std::size_t(e) * WIDTH * hw;
                for (int c = 0; c < WIDTH; c++) init[c] = shared + c * hw;
                if (k == 0) {
                    const vec *in[1] = {act};
                    conv<WIDTH, XB_FIRST>(in, 1, w_step1 + e * 9 * WIDTH, init, 1, first_out, HIDDEN, slope, h, wd);
                } else {
                    const vec *in[3] = {act, rhat[0], act + plane};
                    conv<WIDTH, XB_FIRST>(in, 3, w_step2 + e * 27 * WIDTH, init, 1, first_out, HIDDEN, slope, h, wd);
                }
                const float *bias2[HIDDEN];
                for (int c = 0; c < HIDDEN; c++) bias2[c] = b2 + e * HIDDEN + c;
                conv<HIDDEN, XB_HIDDEN>(hidden_in, HIDDEN, w2 + e * HIDDEN * 9 * HIDDEN, bias2, 0, hidden_out, HIDDEN,
                                slope, h, wd);
                const float *bias3[1] = {b3 + e};
                conv<1, XB_MEAN>(hidden_out, HIDDEN, w3 + e * HIDDEN * 9, bias3, 0,
                           mean_out, 0, slope, h, wd);
                for (int y = 0; y < h; y++)
                    for (int x = 0; x < wd; x++)
                        for (int s = 0; s < SUB; s++) {
                            const std::size_t p = (std::size_t(y + 1) * (wd + 2) + x + 1) * SUB + s;
                            vec r = mean[0][p];
                            if (SKIP) r += h1[HIDDEN][p];
                            if (CHANGE) r += k ? rhat[0][p] : vec{} + r_t[y * wd + x];
                            rhat[0][p] = r;
                            total[s] -= mask[y * wd + x] * r * r;
                        }
            }
        }
        for (int s = 0; s < SUB; s++) {
            vec out = total[s] / float(members);
            std::memcpy(reward + std::size_t(blk) * NB + s * LANES, &out, sizeof(vec));
        }
    }
}
