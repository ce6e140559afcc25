// Fused edge block of PartiallyEquivariantLayer, forward and backward, for float and double.
//
// For every edge (b, i, j) with edge mask w_ij != 0, with d_ij = u_bi - u_bj:
//   e_ij    = |d_ij|^2, or c^2 tanh(|d_ij|^2 / c^2) with a distance bound c > 0
//   pre_ij  = r_bi + s_bj + e_ij * w_e                    (H channels)
//   a_ij    = silu(pre_ij)
//   c_ij    = silu(W_m a_ij + b_m)                        (optional second layer, H x H; else a_ij)
//   y_bi   += w_ij * c_ij                                 (the summed message hidden state)
//   g_ij    = w_ij * w_o . silu(W_g c_ij + b_g)           (optional: phi_u on the message, G wide)
//   pair_bi += g_ij * d_ij                                (the coordinate update's pair sum)
// Receivers are the first R of the N nodes. No edge-sized tensor is written: the backward
// recomputes each edge from the node inputs. Work is split over the batch, so per-node gradients
// need no atomics. H = G = 32 (the paper's width) has a SIMD fast path, with or without the second
// layer; other sizes use the generic loops. ops.cpp makes forward and backward PyTorch operators.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#ifdef _OPENMP
#include <omp.h>
#endif
#include <thread>
#include <type_traits>
#include <vector>
#if defined(__SSE__) || defined(__x86_64__)
#include <xmmintrin.h>
#define SB3_PENGUIN_MXCSR 1
#endif

namespace {

// Flushes subnormal floats to zero (FTZ) and reads them as zero (DAZ) in this thread while in
// scope, and restores the caller's mode on exit. Weights that a strong weight decay pulls towards
// zero (the RPP ablation) make subnormal products, which x86 computes many times slower: without
// this, an RPP run's updates slowed 4x over training (results/medium/runs/*/rpp/0/progress.csv).
// Results differ only below 1.2e-38 (float) and 2.2e-308 (double).
class FlushDenormals {
 public:
#ifdef SB3_PENGUIN_MXCSR
  FlushDenormals() : saved_(_mm_getcsr()) { _mm_setcsr(saved_ | 0x8040u); }  // FTZ | DAZ
  ~FlushDenormals() { _mm_setcsr(saved_); }

 private:
  unsigned int saved_;
#endif
};

constexpr int64_t kMaxWidth = 512;  // the Python side falls back to PyTorch above this
constexpr int64_t kStash = 64;      // edges whose gradients are batched into one W_g (or W_m) update

template <typename T>
struct Args {
  // u, mask, the gate (wg, wgt, bg, wo) and the second layer (wm, wmt, bm) may be null; wg and wm
  // (the backward's) are row-major, wgt and wmt their transposes.
  const T *r, *s, *u, *we, *mask, *wg, *wgt, *bg, *wo, *wm, *wmt, *bm;
  int64_t B, R, N, H, G;
  T bound2;  // c^2 of the distance bound, 0 for none
  T edge_mask(int64_t b, int64_t i, int64_t j) const {
    if (mask == nullptr) return i == j ? T(0) : T(1);  // complete graph without self-edges
    return mask[(b * R + i) * N + j];
  }
  bool second_layer() const { return wmt != nullptr; }
  // d = u_i - u_j; returns the edge feature e_ij (0 without positions).
  T geometry(int64_t b, int64_t i, int64_t j, T& d0, T& d1) const {
    if (u == nullptr) {
      d0 = d1 = T(0);
      return T(0);
    }
    const T* ui = u + (b * N + i) * 2;
    const T* uj = u + (b * N + j) * 2;
    d0 = ui[0] - uj[0];
    d1 = ui[1] - uj[1];
    const T squared = d0 * d0 + d1 * d1;
    return bound2 > T(0) ? bound2 * std::tanh(squared / bound2) : squared;
  }
  // de_ij / d|d_ij|^2 from e_ij: 1 - tanh^2 with a bound.
  T slope(T e) const {
    if (bound2 == T(0)) return T(1);
    const T t = e / bound2;
    return T(1) - t * t;
  }
};

template <typename T>
struct Grads {
  T *gr, *gs, *gu;           // per node: disjoint between batch rows (gu may be null)
  T *gwe, *gwg, *gbg, *gwo, *gwm, *gbm;  // thread-local, summed over threads at the end
};

// The per-sender gradients of graph b start at zero (they are summed over its receivers).
template <typename T>
inline void zero_graph_grads(const Args<T>& A, const Grads<T>& out, int64_t b) {
  std::fill(out.gs + b * A.N * A.H, out.gs + (b + 1) * A.N * A.H, T(0));
  if (out.gu) std::fill(out.gu + b * A.N * 2, out.gu + (b + 1) * A.N * 2, T(0));
}

// dL/du from dL/dd for d = u_i - u_j.
template <typename T>
inline void add_position_grad(const Args<T>& A, const Grads<T>& out, int64_t b, int64_t i, int64_t j, T dd0,
                              T dd1) {
  if (out.gu == nullptr) return;
  T* gi = out.gu + (b * A.N + i) * 2;
  T* gj = out.gu + (b * A.N + j) * 2;
  gi[0] += dd0;
  gi[1] += dd1;
  gj[0] -= dd0;
  gj[1] -= dd1;
}

// Clamped so that exp(-x) never overflows (the vector path assumes finite values). The clamp changes
// sigmoid by less than exp(-80) (float) or exp(-700) (double).
template <typename T>
inline T sigmoid(T x) {
  constexpr T limit = sizeof(T) == 4 ? T(80) : T(700);
  x = std::min(std::max(x, -limit), limit);
  return T(1) / (T(1) + std::exp(-x));
}

// ---------------------------------------------------------------------------------------------
// Generic path: any H, G up to kMaxWidth, scalar loops.
// ---------------------------------------------------------------------------------------------

// t = W x + bias for W (G, H), stored transposed so the inner loop runs over contiguous G.
template <typename T>
inline void linear_row(const T* __restrict__ wt, const T* __restrict__ bias, int64_t H, int64_t G,
                       const T* __restrict__ x, T* __restrict__ t) {
  for (int64_t g = 0; g < G; ++g) t[g] = bias[g];
  for (int64_t h = 0; h < H; ++h) {
    const T xh = x[h];
    const T* __restrict__ row = wt + h * G;
    for (int64_t g = 0; g < G; ++g) t[g] += row[g] * xh;
  }
}

// t = W_g c + b_g for the edge's message c.
template <typename T>
inline void gate_preactivation(const Args<T>& A, const T* __restrict__ c, T* __restrict__ t) {
  linear_row(A.wgt, A.bg, A.H, A.G, c, t);
}

// The second layer: c = silu(z) (and dc = silu'(z) unless null) for z = W_m a + b_m.
template <typename T>
inline void second_layer_row(const Args<T>& A, const T* __restrict__ a, T* __restrict__ c,
                             T* __restrict__ dc) {
  linear_row(A.wmt, A.bm, A.H, A.H, a, c);
  for (int64_t h = 0; h < A.H; ++h) {
    const T z = c[h];
    const T sg = sigmoid(z);
    c[h] = z * sg;
    if (dc) dc[h] = sg * (T(1) + z * (T(1) - sg));
  }
}

// a = silu(p) (and da = silu'(p) unless null) for p = r + s + e * w_e.
template <typename T>
inline void pre_row(const Args<T>& A, const T* __restrict__ r, const T* __restrict__ s, T e, T* __restrict__ a,
                    T* __restrict__ da) {
  for (int64_t h = 0; h < A.H; ++h) {
    const T p = r[h] + s[h] + e * A.we[h];
    const T sg = sigmoid(p);
    a[h] = p * sg;
    if (da) da[h] = sg * (T(1) + p * (T(1) - sg));
  }
}

template <typename T>
void forward_range(const Args<T>& A, T* __restrict__ y, T* __restrict__ pair, int64_t b0, int64_t b1) {
  const int64_t H = A.H;
  T a[kMaxWidth], c[kMaxWidth], t[kMaxWidth];
  const T* x = A.second_layer() ? c : a;  // the edge's message
  for (int64_t b = b0; b < b1; ++b) {
    for (int64_t i = 0; i < A.R; ++i) {
      const int64_t bi = b * A.R + i;
      const T* __restrict__ ri = A.r + bi * H;
      T* __restrict__ yi = y + bi * H;
      for (int64_t h = 0; h < H; ++h) yi[h] = T(0);
      T p0 = T(0), p1 = T(0);
      for (int64_t j = 0; j < A.N; ++j) {
        const T wij = A.edge_mask(b, i, j);
        if (wij == T(0)) continue;
        T d0, d1;
        const T eij = A.geometry(b, i, j, d0, d1);
        pre_row<T>(A, ri, A.s + (b * A.N + j) * H, eij, a, nullptr);
        if (A.second_layer()) second_layer_row<T>(A, a, c, nullptr);
        for (int64_t h = 0; h < H; ++h) yi[h] += wij * x[h];
        if (pair) {
          gate_preactivation(A, x, t);
          T value = T(0);
          for (int64_t g = 0; g < A.G; ++g) value += A.wo[g] * t[g] * sigmoid(t[g]);
          p0 += wij * value * d0;
          p1 += wij * value * d1;
        }
      }
      if (pair) {
        pair[bi * 2] = p0;
        pair[bi * 2 + 1] = p1;
      }
    }
  }
}

// grad W_g += sum_k gt_k a_k^T over the stashed edges (a rank-k update instead of k rank-1s).
template <typename T>
inline void flush_stash(int64_t H, int64_t G, int64_t count, const T* __restrict__ gts, const T* __restrict__ as,
                        T* __restrict__ gwg) {
  for (int64_t g = 0; g < G; ++g) {
    T* __restrict__ row = gwg + g * H;
    for (int64_t k = 0; k < count; ++k) {
      const T gk = gts[k * G + g];
      const T* __restrict__ ak = as + k * H;
      for (int64_t h = 0; h < H; ++h) row[h] += gk * ak[h];
    }
  }
}

template <typename T>
void backward_range(const Args<T>& A, const T* __restrict__ gy, const T* __restrict__ gpair, Grads<T> out,
                    int64_t b0, int64_t b1) {
  const int64_t H = A.H, G = A.G;
  const bool gated = gpair != nullptr && A.wg != nullptr;
  const bool second = A.second_layer();
  T a[kMaxWidth], da[kMaxWidth], ga[kMaxWidth], t[kMaxWidth], gt[kMaxWidth];
  T c[kMaxWidth], dc[kMaxWidth], gc[kMaxWidth];
  const T* x = second ? c : a;  // the edge's message (a without the second layer)
  T* gx = second ? gc : ga;      // dL/dx
  std::vector<T> stash_gt(gated ? kStash * G : 0), stash_a(gated ? kStash * H : 0);
  std::vector<T> stash_gz(second ? kStash * H : 0), stash_in(second ? kStash * H : 0);
  int64_t stashed = 0, stashed_second = 0;
  for (int64_t b = b0; b < b1; ++b) {
    zero_graph_grads(A, out, b);
    for (int64_t i = 0; i < A.R; ++i) {
      const int64_t bi = b * A.R + i;
      const T* __restrict__ ri = A.r + bi * H;
      const T* __restrict__ gyi = gy + bi * H;
      T* __restrict__ gri = out.gr + bi * H;
      for (int64_t h = 0; h < H; ++h) gri[h] = T(0);
      const T gp0 = gated ? gpair[bi * 2] : T(0), gp1 = gated ? gpair[bi * 2 + 1] : T(0);
      for (int64_t j = 0; j < A.N; ++j) {
        const T wij = A.edge_mask(b, i, j);
        if (wij == T(0)) continue;
        T d0, d1;
        const T eij = A.geometry(b, i, j, d0, d1);
        T* __restrict__ gsj = out.gs + (b * A.N + j) * H;
        pre_row<T>(A, ri, A.s + (b * A.N + j) * H, eij, a, da);
        if (second) second_layer_row<T>(A, a, c, dc);
        for (int64_t h = 0; h < H; ++h) gx[h] = wij * gyi[h];
        T dd0 = T(0), dd1 = T(0);  // dL/dd_ij
        if (gated && (gp0 != T(0) || gp1 != T(0))) {
          gate_preactivation(A, x, t);
          const T gg = wij * (gp0 * d0 + gp1 * d1);  // dL/d(w_o . silu(t))
          T value = T(0);
          for (int64_t g = 0; g < G; ++g) {
            const T st = sigmoid(t[g]);
            value += A.wo[g] * t[g] * st;
            out.gwo[g] += gg * t[g] * st;
            gt[g] = gg * A.wo[g] * st * (T(1) + t[g] * (T(1) - st));
            out.gbg[g] += gt[g];
          }
          dd0 = wij * value * gp0;
          dd1 = wij * value * gp1;
          for (int64_t g = 0; g < G; ++g) {
            const T gtg = gt[g];
            const T* __restrict__ row = A.wg + g * H;
            for (int64_t h = 0; h < H; ++h) gx[h] += row[h] * gtg;
          }
          for (int64_t g = 0; g < G; ++g) stash_gt[stashed * G + g] = gt[g];
          for (int64_t h = 0; h < H; ++h) stash_a[stashed * H + h] = x[h];
          if (++stashed == kStash) {
            flush_stash(H, G, stashed, stash_gt.data(), stash_a.data(), out.gwg);
            stashed = 0;
          }
        }
        if (second) {
          // gc becomes dL/dz for z = W_m a + b_m; then ga = W_m^T dL/dz, grad W_m += dL/dz a^T.
          for (int64_t h = 0; h < H; ++h) {
            gc[h] *= dc[h];
            out.gbm[h] += gc[h];
            ga[h] = T(0);
          }
          for (int64_t g = 0; g < H; ++g) {
            const T gzg = gc[g];
            const T* __restrict__ row = A.wm + g * H;
            for (int64_t h = 0; h < H; ++h) ga[h] += row[h] * gzg;
          }
          for (int64_t h = 0; h < H; ++h) {
            stash_gz[stashed_second * H + h] = gc[h];
            stash_in[stashed_second * H + h] = a[h];
          }
          if (++stashed_second == kStash) {
            flush_stash(H, H, stashed_second, stash_gz.data(), stash_in.data(), out.gwm);
            stashed_second = 0;
          }
        }
        T ge = T(0);
        for (int64_t h = 0; h < H; ++h) {
          const T gp = ga[h] * da[h];
          gri[h] += gp;
          gsj[h] += gp;
          out.gwe[h] += gp * eij;
          ge += gp * A.we[h];
        }
        const T ge2 = T(2) * ge * A.slope(eij);
        add_position_grad(A, out, b, i, j, dd0 + ge2 * d0, dd1 + ge2 * d1);
      }
    }
  }
  if (stashed) flush_stash(H, G, stashed, stash_gt.data(), stash_a.data(), out.gwg);
  if (stashed_second) flush_stash(H, H, stashed_second, stash_gz.data(), stash_in.data(), out.gwm);
}

// ---------------------------------------------------------------------------------------------
// Fast path for H = G = 32 with explicit SIMD vectors (GCC/Clang vector extensions): each row of
// 32 channels is kRow vectors of one register each, exp is an inline polynomial, and the gate's matrix
// products are done for a block of up to kBlock edges at a time, so each weight row loaded from
// L1 feeds kBlock fused multiply-adds.
// ---------------------------------------------------------------------------------------------
constexpr int64_t kWidth = 32;
constexpr int64_t kBlock = 6;
/* One vector register: 64 bytes with AVX-512, else 32. 64-byte vectors on a 32-byte machine are
   split into register pairs, and with 16 registers instead of 32 the blocks spill: about 10x
   slower than PyTorch on an AVX2 CPU. */
#ifdef __AVX512F__
#define SB3P_VECTOR_BYTES 64
#else
#define SB3P_VECTOR_BYTES 32
#endif
// The vector registers that register blocks are sized for: 32 zmm with AVX-512, 16 ymm with AVX2
// (NEON's 32 q registers hold 16 of these 32-byte vectors).
constexpr int64_t kRegisters = SB3P_VECTOR_BYTES == 64 ? 32 : 16;

template <typename T>
struct Simd {
  typedef T V __attribute__((vector_size(SB3P_VECTOR_BYTES)));
  static constexpr int64_t kLanes = SB3P_VECTOR_BYTES / sizeof(T);
  static constexpr int64_t kRow = kWidth / kLanes;
  using Row = V[kRow];

  static V load(const T* p) {
    V v;
    std::memcpy(&v, p, sizeof(V));
    return v;
  }
  static void store(T* p, V v) { std::memcpy(p, &v, sizeof(V)); }
  static V splat(T x) { return V{} + x; }
  static T sum(V v) {
    T total = T(0);
    for (int64_t l = 0; l < kLanes; ++l) total += v[l];
    return total;
  }

  // exp(x) by Cody-Waite range reduction x = n ln2 + r, |r| <= ln2 / 2, and a Taylor polynomial
  // (degree 7 for float, 13 for double: below 1 ulp of truncation error), times 2^n built in the
  // exponent bits. x is clamped to +-80 (float) or +-700 (double), which changes sigmoid by less
  // than exp(-80).
  static V exp(V x) {
    constexpr bool single = sizeof(T) == 4;
    const T limit = single ? T(80) : T(700);
    x = x < -limit ? splat(-limit) : x;
    x = x > limit ? splat(limit) : x;
    const T magic = single ? T(12582912.0) : T(6755399441055744.0);  // 1.5 * 2^(mantissa bits)
    const V n = (x * T(1.4426950408889634) + magic) - magic;           // round to nearest
    const V r = (x - n * T(0.693145751953125)) - n * T(1.4286068203094172e-06);
    constexpr int degree = single ? 7 : 13;
    V p = splat(inverse_factorial(degree));
    for (int k = degree - 1; k >= 0; --k) p = p * r + inverse_factorial(k);  // Horner: one FMA a term
    if constexpr (single) {
      typedef int32_t I __attribute__((vector_size(SB3P_VECTOR_BYTES)));
      const I bits = (__builtin_convertvector(n, I) + 127) << 23;
      V scale;
      std::memcpy(&scale, &bits, sizeof(V));
      return p * scale;
    } else {
      typedef int64_t I __attribute__((vector_size(SB3P_VECTOR_BYTES)));
      const I bits = (__builtin_convertvector(n, I) + 1023) << 52;
      V scale;
      std::memcpy(&scale, &bits, sizeof(V));
      return p * scale;
    }
  }
  static constexpr T inverse_factorial(int k) {
    T value = T(1);
    for (int i = 2; i <= k; ++i) value /= T(i);
    return value;
  }
  static V sigmoid(V x) { return T(1) / (T(1) + exp(-x)); }
};

// Calls fn(std::integral_constant<int64_t, n>{}) for 1 <= n <= kBlock.
template <typename F>
inline void for_block(int64_t n, F&& fn) {
  static_assert(kBlock == 6, "for_block's cases are 1 to kBlock");
  switch (n) {
    case 1: return fn(std::integral_constant<int64_t, 1>{});
    case 2: return fn(std::integral_constant<int64_t, 2>{});
    case 3: return fn(std::integral_constant<int64_t, 3>{});
    case 4: return fn(std::integral_constant<int64_t, 4>{});
    case 5: return fn(std::integral_constant<int64_t, 5>{});
    case 6: return fn(std::integral_constant<int64_t, 6>{});
    default: return;
  }
}

// The most vectors of a row that kRows rows of accumulators, one weight row and a broadcast hold
// in the vector registers, as a divisor of the row's kRow vectors (at least 1).
constexpr int64_t column_group(int64_t row_vectors, int64_t rows) {
  for (int64_t c = row_vectors; c > 1; --c)
    if (row_vectors % c == 0 && rows * c + c + 1 <= kRegisters) return c;
  return 1;
}

template <typename T>
struct FastEdges {
  using S = Simd<T>;
  using V = typename S::V;
  static constexpr int64_t K = S::kRow;
  static constexpr int64_t kGroup = column_group(K, kBlock);
  const Args<T>& A;

  // a = silu(p) (and da = silu'(p)) for p = r + s + e * we.
  void pre(const V* r, const T* s, T e, V* a, V* da) const {
    for (int64_t k = 0; k < K; ++k) {
      const V p = r[k] + S::load(s + k * S::kLanes) + e * S::load(A.we + k * S::kLanes);
      const V sg = S::sigmoid(p);
      a[k] = p * sg;
      if (da) da[k] = sg * (T(1) + p * (T(1) - sg));
    }
  }

  // t_n = W a_n + bias for the n edges of a block (W transposed: row h is column h of W). The
  // block's accumulators stay in registers only where their number is known at compile time, so
  // n is a template argument (dispatched by `for_block`), and the columns go in groups of kGroup
  // vectors that fit the registers with one weight row and a broadcast.
  template <int64_t kN>
  static void linear_block_n(const T* __restrict__ wt, const T* __restrict__ bias, const V (*a)[K], V (*t)[K]) {
    for (int64_t k0 = 0; k0 < K; k0 += kGroup) {
      V acc[kN][kGroup];
      for (int64_t x = 0; x < kN; ++x)
        for (int64_t c = 0; c < kGroup; ++c) acc[x][c] = S::load(bias + (k0 + c) * S::kLanes);
      for (int64_t h = 0; h < kWidth; ++h) {
        V w[kGroup];
        for (int64_t c = 0; c < kGroup; ++c) w[c] = S::load(wt + h * kWidth + (k0 + c) * S::kLanes);
        for (int64_t x = 0; x < kN; ++x) {
          const T ah = a[x][h / S::kLanes][h % S::kLanes];
          for (int64_t c = 0; c < kGroup; ++c) acc[x][c] += w[c] * ah;
        }
      }
      for (int64_t x = 0; x < kN; ++x)
        for (int64_t c = 0; c < kGroup; ++c) t[x][k0 + c] = acc[x][c];
    }
  }
  static void linear_block(int64_t n, const T* wt, const T* bias, const V (*a)[K], V (*t)[K]) {
    for_block(n, [&](auto kN) { linear_block_n<decltype(kN)::value>(wt, bias, a, t); });
  }

  // The backward of t_n = W a_n + b: ga_n += W^T gt_n and grad W += sum_n gt_n a_n^T, one row g of
  // W at a time, in column groups as above.
  template <int64_t kN>
  static void linear_block_backward_n(const T* __restrict__ w, const V (*gt)[K], const V (*a)[K], V (*ga)[K],
                                      T* __restrict__ gw) {
    for (int64_t k0 = 0; k0 < K; k0 += kGroup) {
      V acc[kN][kGroup];
      for (int64_t x = 0; x < kN; ++x)
        for (int64_t c = 0; c < kGroup; ++c) acc[x][c] = ga[x][k0 + c];
      for (int64_t g = 0; g < kWidth; ++g) {
        V wrow[kGroup], grow[kGroup];
        for (int64_t c = 0; c < kGroup; ++c) {
          wrow[c] = S::load(w + g * kWidth + (k0 + c) * S::kLanes);
          grow[c] = S::load(gw + g * kWidth + (k0 + c) * S::kLanes);
        }
        for (int64_t x = 0; x < kN; ++x) {
          const T gtg = gt[x][g / S::kLanes][g % S::kLanes];
          for (int64_t c = 0; c < kGroup; ++c) {
            acc[x][c] += wrow[c] * gtg;
            grow[c] += gtg * a[x][k0 + c];
          }
        }
        for (int64_t c = 0; c < kGroup; ++c) S::store(gw + g * kWidth + (k0 + c) * S::kLanes, grow[c]);
      }
      for (int64_t x = 0; x < kN; ++x)
        for (int64_t c = 0; c < kGroup; ++c) ga[x][k0 + c] = acc[x][c];
    }
  }
  static void linear_block_backward(int64_t n, const T* w, const V (*gt)[K], const V (*a)[K], V (*ga)[K], T* gw) {
    for_block(n, [&](auto kN) { linear_block_backward_n<decltype(kN)::value>(w, gt, a, ga, gw); });
  }

  // t_n = W_g c_n + b_g for the messages c_n of a block.
  void gate_preactivation(int64_t n, const V (*c)[K], V (*t)[K]) const { linear_block(n, A.wgt, A.bg, c, t); }

  // The second layer: c_n = silu(z_n) (and dc_n = silu'(z_n) unless null) for z_n = W_m a_n + b_m.
  void second_layer(int64_t n, const V (*a)[K], V (*c)[K], V (*dc)[K]) const {
    linear_block(n, A.wmt, A.bm, a, c);
    for (int64_t x = 0; x < n; ++x)
      for (int64_t k = 0; k < K; ++k) {
        const V z = c[x][k];
        const V sg = S::sigmoid(z);
        c[x][k] = z * sg;
        if (dc) dc[x][k] = sg * (T(1) + z * (T(1) - sg));
      }
  }

  void forward(T* __restrict__ y, T* __restrict__ pair, int64_t b0, int64_t b1) const {
    V a[kBlock][K], c[kBlock][K], t[kBlock][K];
    T masks[kBlock], d0[kBlock], d1[kBlock];
    const bool second = A.second_layer();
    const V (*x_in)[K] = second ? c : a;  // the edges' messages (a without the second layer)
    for (int64_t b = b0; b < b1; ++b) {
      for (int64_t i = 0; i < A.R; ++i) {
        const int64_t bi = b * A.R + i;
        V r[K], acc[K];
        for (int64_t k = 0; k < K; ++k) {
          r[k] = S::load(A.r + bi * kWidth + k * S::kLanes);
          acc[k] = V{};
        }
        T p0 = T(0), p1 = T(0);
        int64_t j = 0;
        while (j < A.N) {
          int64_t n = 0;
          for (; j < A.N && n < kBlock; ++j) {
            const T wij = A.edge_mask(b, i, j);
            if (wij == T(0)) continue;
            const T eij = A.geometry(b, i, j, d0[n], d1[n]);
            pre(r, A.s + (b * A.N + j) * kWidth, eij, a[n], nullptr);
            if (!second)
              for (int64_t k = 0; k < K; ++k) acc[k] += wij * a[n][k];
            masks[n] = wij;
            ++n;
          }
          if (second && n > 0) {
            second_layer(n, a, c, nullptr);
            for (int64_t x = 0; x < n; ++x)
              for (int64_t k = 0; k < K; ++k) acc[k] += masks[x] * c[x][k];
          }
          if (!pair || n == 0) continue;
          gate_preactivation(n, x_in, t);
          for (int64_t x = 0; x < n; ++x) {
            V value{};
            for (int64_t k = 0; k < K; ++k)
              value += S::load(A.wo + k * S::kLanes) * t[x][k] * S::sigmoid(t[x][k]);
            const T gate = masks[x] * S::sum(value);
            p0 += gate * d0[x];
            p1 += gate * d1[x];
          }
        }
        for (int64_t k = 0; k < K; ++k) S::store(y + bi * kWidth + k * S::kLanes, acc[k]);
        if (pair) {
          pair[bi * 2] = p0;
          pair[bi * 2 + 1] = p1;
        }
      }
    }
  }

  void backward(const T* __restrict__ gy, const T* __restrict__ gpair, const Grads<T>& out, int64_t b0,
                int64_t b1) const {
    const bool gated = gpair != nullptr && A.wg != nullptr;
    const bool second = A.second_layer();
    V a[kBlock][K], da[kBlock][K], ga[kBlock][K], t[kBlock][K], gt[kBlock][K];
    V c[kBlock][K], dc[kBlock][K], gc[kBlock][K];
    const V (*x_in)[K] = second ? c : a;  // the edges' messages (a without the second layer)
    V (*gx)[K] = second ? gc : ga;        // dL/dx
    int64_t cols[kBlock];
    T edges[kBlock], masks[kBlock], d0[kBlock], d1[kBlock], dd0[kBlock], dd1[kBlock];
    V gwe[K] = {}, gbg[K] = {}, gwo[K] = {}, gbm[K] = {};
    for (int64_t b = b0; b < b1; ++b) {
      zero_graph_grads(A, out, b);
      for (int64_t i = 0; i < A.R; ++i) {
        const int64_t bi = b * A.R + i;
        V r[K], gy_i[K], gr[K];
        for (int64_t k = 0; k < K; ++k) {
          r[k] = S::load(A.r + bi * kWidth + k * S::kLanes);
          gy_i[k] = S::load(gy + bi * kWidth + k * S::kLanes);
          gr[k] = V{};
        }
        const T gp0 = gated ? gpair[bi * 2] : T(0), gp1 = gated ? gpair[bi * 2 + 1] : T(0);
        const bool gate_this_row = gated && (gp0 != T(0) || gp1 != T(0));
        int64_t j = 0;
        while (j < A.N) {
          int64_t n = 0;
          for (; j < A.N && n < kBlock; ++j) {
            const T wij = A.edge_mask(b, i, j);
            if (wij == T(0)) continue;
            edges[n] = A.geometry(b, i, j, d0[n], d1[n]);
            pre(r, A.s + (b * A.N + j) * kWidth, edges[n], a[n], da[n]);
            for (int64_t k = 0; k < K; ++k) gx[n][k] = wij * gy_i[k];
            masks[n] = wij;
            dd0[n] = dd1[n] = T(0);
            cols[n] = j;
            ++n;
          }
          if (second && n > 0) second_layer(n, a, c, dc);
          if (gate_this_row && n > 0) {
            gate_preactivation(n, x_in, t);
            for (int64_t x = 0; x < n; ++x) {
              const T gg = masks[x] * (gp0 * d0[x] + gp1 * d1[x]);  // dL/d(w_o . silu(t))
              V value{};
              for (int64_t k = 0; k < K; ++k) {
                const V st = S::sigmoid(t[x][k]);
                const V wo = S::load(A.wo + k * S::kLanes);
                value += wo * t[x][k] * st;
                gwo[k] += gg * t[x][k] * st;
                gt[x][k] = gg * wo * st * (T(1) + t[x][k] * (T(1) - st));
                gbg[k] += gt[x][k];
              }
              const T gate = masks[x] * S::sum(value);
              dd0[x] = gate * gp0;
              dd1[x] = gate * gp1;
            }
            linear_block_backward(n, A.wg, gt, x_in, gx, out.gwg);
          }
          if (second && n > 0) {
            // gc becomes dL/dz for z = W_m a + b_m; then ga = W_m^T dL/dz, grad W_m += dL/dz a^T.
            for (int64_t x = 0; x < n; ++x)
              for (int64_t k = 0; k < K; ++k) {
                gc[x][k] *= dc[x][k];
                gbm[k] += gc[x][k];
                ga[x][k] = V{};
              }
            linear_block_backward(n, A.wm, gc, a, ga, out.gwm);
          }
          for (int64_t x = 0; x < n; ++x) {
            T* gs = out.gs + (b * A.N + cols[x]) * kWidth;
            V ge{};
            for (int64_t k = 0; k < K; ++k) {
              const V gp = ga[x][k] * da[x][k];
              gr[k] += gp;
              S::store(gs + k * S::kLanes, S::load(gs + k * S::kLanes) + gp);
              gwe[k] += gp * edges[x];
              ge += gp * S::load(A.we + k * S::kLanes);
            }
            const T ge_sum = T(2) * S::sum(ge) * A.slope(edges[x]);
            add_position_grad(A, out, b, i, cols[x], dd0[x] + ge_sum * d0[x], dd1[x] + ge_sum * d1[x]);
          }
        }
        for (int64_t k = 0; k < K; ++k) S::store(out.gr + bi * kWidth + k * S::kLanes, gr[k]);
      }
    }
    for (int64_t k = 0; k < K; ++k) {
      S::store(out.gwe + k * S::kLanes, S::load(out.gwe + k * S::kLanes) + gwe[k]);
      if (A.wg) {
        S::store(out.gbg + k * S::kLanes, S::load(out.gbg + k * S::kLanes) + gbg[k]);
        S::store(out.gwo + k * S::kLanes, S::load(out.gwo + k * S::kLanes) + gwo[k]);
      }
      if (second) S::store(out.gbm + k * S::kLanes, S::load(out.gbm + k * S::kLanes) + gbm[k]);
    }
  }
};

// Splits the batch over n threads. Built with OpenMP, the kernel joins the process's OpenMP
// runtime: torch's (libgomp.so.1 is loaded once), whose workers are already spinning between
// torch's own parallel regions, so they pick the work up at once instead of competing with it.
template <typename F>
void parallel(int64_t B, int64_t n, F fn) {
  if (n <= 1) {
    fn(int64_t(0), int64_t(0), B);
    return;
  }
#ifdef _OPENMP
#pragma omp parallel num_threads(n)
  {
    FlushDenormals flush;
    const int64_t k = omp_get_thread_num(), threads = omp_get_num_threads();
    fn(k, B * k / threads, B * (k + 1) / threads);
  }
#else
  std::vector<std::thread> workers;
  for (int64_t k = 1; k < n; ++k)
    workers.emplace_back([&fn, k, B, n] {
      FlushDenormals flush;
      fn(k, B * k / n, B * (k + 1) / n);
    });
  fn(int64_t(0), int64_t(0), B / n);
  for (auto& w : workers) w.join();
#endif
}

// The forward has no row-major W_g (wg), only its transpose (wgt): test that for the gate.
template <typename T>
bool fast(const Args<T>& A) {
  return A.H == kWidth && (A.G == kWidth || A.wgt == nullptr);
}

template <typename T>
void forward(const Args<T>& A, T* y, T* pair, int n_threads) {
  const int64_t n = std::max<int64_t>(1, std::min<int64_t>(n_threads, A.B));
  parallel(A.B, n, [&](int64_t, int64_t b0, int64_t b1) {
    if (fast(A))
      FastEdges<T>{A}.forward(y, pair, b0, b1);
    else
      forward_range<T>(A, y, pair, b0, b1);
  });
}

template <typename T>
void backward(const Args<T>& A, const T* gy, const T* gpair, T* gr, T* gs, T* gu, T* gwe, T* gwg, T* gbg,
              T* gwo, T* gwm, T* gbm, int n_threads) {
  const int64_t n = std::max<int64_t>(1, std::min<int64_t>(n_threads, A.B));
  const int64_t H = A.H, G = A.wg ? A.G : 0, M = A.second_layer() ? H : 0;
  const int64_t width = H + G * H + 2 * G + M * H + M;  // per-thread gwe, gwg, gbg, gwo, gwm, gbm
  std::vector<T> acc(n * width, T(0));
  parallel(A.B, n, [&](int64_t k, int64_t b0, int64_t b1) {
    T* base = acc.data() + k * width;
    T* second = base + H + G * H + 2 * G;
    Grads<T> out{gr, gs, gu, base, base + H, base + H + G * H, base + H + G * H + G, second,
                 second + M * H};
    if (fast(A))
      FastEdges<T>{A}.backward(gy, gpair, out, b0, b1);
    else
      backward_range<T>(A, gy, gpair, out, b0, b1);
  });
  T* outputs[6] = {gwe, gwg, gbg, gwo, gwm, gbm};
  const int64_t sizes[6] = {H, G * H, G, G, M * H, M};
  for (int64_t part = 0, offset = 0; part < 6; offset += sizes[part], ++part) {
    if (outputs[part] == nullptr) continue;  // e.g. no w_e without positions
    for (int64_t x = 0; x < sizes[part]; ++x) {
      T total = T(0);
      for (int64_t k = 0; k < n; ++k) total += acc[k * width + offset + x];
      outputs[part][x] = total;
    }
  }
}

// w_e = 0 without positions (the kernel reads w_e unconditionally).
template <typename T>
const T* zeros() {
  static const T values[kMaxWidth] = {};
  return values;
}

}  // namespace
