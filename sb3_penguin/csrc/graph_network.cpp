// Inference forward of a whole GraphNetwork (sb3_penguin/networks.py) in one call, for float and
// double: the embedding and every PartiallyEquivariantLayer, with the edge block of
// edge_messages.cpp. There is no backward: it runs while gradients are off (rollouts, evaluation,
// predict), where PyTorch would spend most of the time dispatching small ops. The tests hold it
// equal to the PyTorch layers in float64 (tests/test_inference.py).
#include "edge_messages.cpp"

namespace {

// The parameters of one layer, by slot, as PyTorch holds them: nn.Linear weights (out, in),
// row-major. A slot is null where the layer lacks that part. The native code takes the blocks it
// needs (transposed, and the affine form's gate folded through W_2) on every call, so it always
// reads the parameters' current values.
enum Slot : int64_t {
  kMsgFirst,        // phi_m first Linear (H, 2H + 1) on [h_i, h_j, |u_i - u_j|^2]
  kMsgFirstBias,    // (H)
  kMsgSecond,       // phi_m second Linear (H, H): per edge (reference form) or per node (affine)
  kMsgSecondBias,   // (H)
  kGateIn,          // phi_u first Linear (G, H)
  kGateInBias,      // (G)
  kGateOut,         // phi_u second Linear (1, G)
  kNeqFirst,        // phi_n first Linear (H, 2Z) on [h_i, u_i, v_i, h_j, u_j, v_j]
  kNeqFirstBias,    // (H)
  kNeqSecond,       // phi_n second Linear (H, H)
  kNeqSecondBias,   // (H)
  kHiddenIn,        // phi_h first Linear (H, 2H) on [h_i, m_i]
  kHiddenInBias,    // (H)
  kNodeOut,         // phi_h's h output (H, H)
  kNodeOutBias,     // (H)
  kScaleIn,         // phi_e first Linear (H, H)
  kScaleInBias,     // (H)
  kScaleOut,        // phi_e second Linear (1, H)
  kScaleOutBias,    // (1)
  kVectorIn,        // phi_v first Linear (H, H)
  kVectorInBias,    // (H)
  kVectorOut,       // phi_v second Linear (V, H)
  kVectorOutBias,   // (V)
  kCoordOut,        // phi_h's u^p output (2, H)
  kCoordOutBias,    // (2)
  kSlots
};

// Per-layer integers: which branches run, the coordinate update, the edge MLP form, receivers.
enum Flag : int64_t { kUseEq, kUseNeq, kCoords, kEgnn, kAffine, kReceivers, kFlags };

// y[r] = (accumulate ? y[r] : 0) + W x[r] + b for rows r, W given transposed as wt (in, out).
// Widths that are whole SIMD vectors (up to four) keep a block of rows in registers.
template <typename T, int64_t KV>
void dense_simd(const T* __restrict__ x, int64_t rows, int64_t in, int64_t x_stride, const T* __restrict__ wt,
                const T* __restrict__ b, T* __restrict__ y, bool accumulate) {
  using S = Simd<T>;
  using V = typename S::V;
  constexpr int64_t L = S::kLanes, out = KV * S::kLanes, kRows = 4;
  for (int64_t r = 0; r < rows; r += kRows) {
    const int64_t n = std::min(kRows, rows - r);
    V acc[kRows][KV];
    for (int64_t q = 0; q < kRows; ++q)
      for (int64_t v = 0; v < KV; ++v) {
        V init = b ? S::load(b + v * L) : V{};
        if (accumulate && q < n) init += S::load(y + (r + q) * out + v * L);
        acc[q][v] = init;
      }
    const T* __restrict__ xr = x + r * x_stride;
    if (n == kRows) {
      for (int64_t k = 0; k < in; ++k) {
        V w[KV];
        for (int64_t v = 0; v < KV; ++v) w[v] = S::load(wt + k * out + v * L);
        for (int64_t q = 0; q < kRows; ++q) {
          const T xk = xr[q * x_stride + k];
          for (int64_t v = 0; v < KV; ++v) acc[q][v] += w[v] * xk;
        }
      }
    } else {
      for (int64_t k = 0; k < in; ++k)
        for (int64_t q = 0; q < n; ++q) {
          const T xk = xr[q * x_stride + k];
          for (int64_t v = 0; v < KV; ++v) acc[q][v] += S::load(wt + k * out + v * L) * xk;
        }
    }
    for (int64_t q = 0; q < n; ++q)
      for (int64_t v = 0; v < KV; ++v) S::store(y + (r + q) * out + v * L, acc[q][v]);
  }
}

template <typename T>
void dense(const T* __restrict__ x, int64_t rows, int64_t in, int64_t x_stride, const T* __restrict__ wt,
           const T* __restrict__ b, int64_t out, T* __restrict__ y, bool accumulate = false) {
  constexpr int64_t L = Simd<T>::kLanes;
  switch (out % L == 0 ? out / L : 0) {
    case 1: return dense_simd<T, 1>(x, rows, in, x_stride, wt, b, y, accumulate);
    case 2: return dense_simd<T, 2>(x, rows, in, x_stride, wt, b, y, accumulate);
    case 3: return dense_simd<T, 3>(x, rows, in, x_stride, wt, b, y, accumulate);
    case 4: return dense_simd<T, 4>(x, rows, in, x_stride, wt, b, y, accumulate);
    default: break;
  }
  for (int64_t r = 0; r < rows; ++r) {
    const T* __restrict__ xr = x + r * x_stride;
    T* __restrict__ yr = y + r * out;
    if (!accumulate)
      for (int64_t o = 0; o < out; ++o) yr[o] = b ? b[o] : T(0);
    else if (b)
      for (int64_t o = 0; o < out; ++o) yr[o] += b[o];
    for (int64_t k = 0; k < in; ++k) {
      const T xk = xr[k];
      const T* __restrict__ w = wt + k * out;
      for (int64_t o = 0; o < out; ++o) yr[o] += w[o] * xk;
    }
  }
}

// The same for the first R of every graph's N rows (the receivers), written as B * R rows.
template <typename T>
void dense_receivers(const T* x, int64_t B, int64_t N, int64_t R, int64_t in, int64_t x_stride, const T* wt,
                     const T* b, int64_t out, T* y, bool accumulate = false) {
  if (R == N) return dense(x, B * N, in, x_stride, wt, b, out, y, accumulate);
  for (int64_t g = 0; g < B; ++g)
    dense(x + g * N * x_stride, R, in, x_stride, wt, b, out, y + g * R * out, accumulate);
}

// dst (in, out) = columns [c0, c0 + in) of W (out, ld), transposed.
template <typename T>
std::vector<T> transposed(const T* w, int64_t out, int64_t ld, int64_t c0, int64_t in) {
  std::vector<T> dst(in * out);
  for (int64_t o = 0; o < out; ++o)
    for (int64_t k = 0; k < in; ++k) dst[k * out + o] = w[o * ld + c0 + k];
  return dst;
}

template <typename T>
void silu_inplace(T* x, int64_t n) {
  using S = Simd<T>;
  int64_t k = 0;
  for (; k + S::kLanes <= n; k += S::kLanes) {
    const typename S::V v = S::load(x + k);
    S::store(x + k, v * S::sigmoid(v));
  }
  for (; k < n; ++k) x[k] = x[k] * sigmoid(x[k]);
}

// torch.lerp's formula: start + w (end - start) below w = 0.5, end - (end - start)(1 - w) above.
template <typename T>
inline T lerp(T start, T end, T w) {
  return w < T(0.5) ? start + w * (end - start) : end - (end - start) * (T(1) - w);
}

template <typename T>
struct Network {
  const T* const* weights;  // n_layers * kSlots
  const int64_t* flags;     // n_layers * kFlags
  const T* embedding;       // (H, F)
  const T* embedding_bias;  // (H)
  const T *positions, *vectors, *features, *alpha, *mask, *neighbours;
  T alpha_constant;
  int64_t B, N, F, V, H, L;
  int n_threads;

  T receiver_alpha(int64_t b, int64_t i) const { return alpha ? alpha[b * N + i] : alpha_constant; }
  T receiver_neighbours(int64_t b, int64_t i) const { return neighbours ? neighbours[b * N + i] : T(N - 1); }

  // One edge MLP over every edge: the summed messages (and, with a gate, the pair sum) of the B * R
  // receivers from their first Linear's node terms r, s. second/second_bias: its second Linear.
  void edges(const T* r, const T* s, const T* u, const T* we, const T* mask_r, const T* second,
             const T* second_bias, bool affine, const T* const* w, int64_t R, T* y, T* pair) const {
    const std::vector<T> second_t = transposed(second, H, H, 0, H);
    std::vector<T> gate_t, gate_bias;
    const bool gated = pair != nullptr;
    if (gated) {
      const T* gate_in = w[kGateIn];
      const T* gate_in_bias = w[kGateInBias];
      if (affine) {  // the gate acts on W_2 a + b_2: fold W_2 into the gate's first Linear
        gate_t.assign(H * H, T(0));
        gate_bias.assign(gate_in_bias, gate_in_bias + H);
        for (int64_t g = 0; g < H; ++g)
          for (int64_t k = 0; k < H; ++k) {
            T total = T(0);
            for (int64_t m = 0; m < H; ++m) total += gate_in[g * H + m] * second[m * H + k];
            gate_t[k * H + g] = total;
            gate_bias[g] += gate_in[g * H + k] * second_bias[k];
          }
      } else {
        gate_t = transposed(gate_in, H, H, 0, H);
        gate_bias.assign(gate_in_bias, gate_in_bias + H);
      }
    }
    const Args<T> A{r,
                    s,
                    u,
                    we ? we : zeros<T>(),
                    mask_r,
                    nullptr,
                    gated ? gate_t.data() : nullptr,
                    gated ? gate_bias.data() : nullptr,
                    gated ? w[kGateOut] : nullptr,
                    nullptr,
                    affine ? nullptr : second_t.data(),
                    affine ? nullptr : second_bias,
                    B,
                    R,
                    N,
                    H,
                    gated ? H : 0};
    forward<T>(A, y, pair, n_threads);
    if (!affine) return;
    // Affine form: m_i = W_2 y_i + n_i b_2, the second Linear once per node.
    const std::vector<T> summed(y, y + B * R * H);
    dense(summed.data(), B * R, H, H, second_t.data(), static_cast<const T*>(nullptr), H, y);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < R; ++i) {
        const T n = receiver_neighbours(b, i);
        T* row = y + (b * R + i) * H;
        for (int64_t k = 0; k < H; ++k) row[k] += n * second_bias[k];
      }
  }

  // A two-layer MLP of width H on rows x: out (rows, out_dim) = W_2 silu(W_1 x + b_1) + b_2.
  void mlp(const T* x, int64_t B_, int64_t N_, int64_t R, const T* w1, const T* b1, const T* w2, const T* b2,
           int64_t out_dim, T* out) const {
    const std::vector<T> w1_t = transposed(w1, H, H, 0, H), w2_t = transposed(w2, out_dim, H, 0, H);
    std::vector<T> inner(B_ * R * H);
    dense_receivers(x, B_, N_, R, H, H, w1_t.data(), b1, H, inner.data());
    silu_inplace(inner.data(), B_ * R * H);
    dense(inner.data(), B_ * R, H, H, w2_t.data(), b2, out_dim, out);
  }

  void run(T* h_out, T* u_out) const {
    std::vector<T> h(B * N * H), u(positions, positions + B * N * 2);
    {
      const std::vector<T> embedding_t = transposed(embedding, H, F, 0, F);
      dense(features, B * N, F, F, embedding_t.data(), embedding_bias, H, h.data());
    }
    const int64_t Z = H + 2 + 2 * V;
    std::vector<T> r(B * N * H), s(B * N * H), m_eq(B * N * H), m_neq(B * N * H), pair(B * N * 2);
    std::vector<T> hidden(B * N * H), h_new(B * N * H), u_new(B * N * 2), mask_r, z, scale, gain, u_p;
    for (int64_t l = 0; l < L; ++l) {
      const T* const* w = weights + l * kSlots;
      const int64_t* f = flags + l * kFlags;
      const bool eq = f[kUseEq], neq = f[kUseNeq], coords = f[kCoords], affine = f[kAffine];
      const int64_t R = f[kReceivers];
      if (mask && R < N) {  // the receivers' rows of the edge mask, (B, R, N)
        mask_r.resize(B * R * N);
        for (int64_t b = 0; b < B; ++b)
          std::copy(mask + b * N * N, mask + b * N * N + R * N, mask_r.begin() + b * R * N);
      }
      const T* mask_l = mask && R < N ? mask_r.data() : mask;
      if (eq) {
        const T* first = w[kMsgFirst];  // (H, 2H + 1)
        const int64_t ld = 2 * H + 1;
        const std::vector<T> receiver_t = transposed(first, H, ld, 0, H), sender_t = transposed(first, H, ld, H, H);
        std::vector<T> distance(H);
        for (int64_t k = 0; k < H; ++k) distance[k] = first[k * ld + 2 * H];
        dense_receivers(h.data(), B, N, R, H, H, receiver_t.data(), w[kMsgFirstBias], H, r.data());
        dense(h.data(), B * N, H, H, sender_t.data(), static_cast<const T*>(nullptr), H, s.data());
        edges(r.data(), s.data(), u.data(), distance.data(), mask_l, w[kMsgSecond], w[kMsgSecondBias], affine, w,
              R, m_eq.data(), coords ? pair.data() : nullptr);
      }
      if (neq) {
        z.resize(B * N * Z);
        for (int64_t row = 0; row < B * N; ++row) {
          T* zr = &z[row * Z];
          std::copy(&h[row * H], &h[row * H] + H, zr);
          zr[H] = u[row * 2];
          zr[H + 1] = u[row * 2 + 1];
          std::copy(vectors + row * V * 2, vectors + (row + 1) * V * 2, zr + H + 2);
        }
        const T* first = w[kNeqFirst];  // (H, 2Z)
        const std::vector<T> receiver_t = transposed(first, H, 2 * Z, 0, Z), sender_t = transposed(first, H, 2 * Z, Z, Z);
        dense_receivers(z.data(), B, N, R, Z, Z, receiver_t.data(), w[kNeqFirstBias], H, r.data());
        dense(z.data(), B * N, Z, Z, sender_t.data(), static_cast<const T*>(nullptr), H, s.data());
        edges(r.data(), s.data(), nullptr, nullptr, mask_l, w[kNeqSecond], w[kNeqSecondBias], affine, w, R,
              m_neq.data(), nullptr);
      }
      T* message = eq ? m_eq.data() : m_neq.data();
      if (eq && neq)
        for (int64_t b = 0; b < B; ++b)
          for (int64_t i = 0; i < R; ++i) {
            const T a = receiver_alpha(b, i);
            T* me = &m_eq[(b * R + i) * H];
            const T* mn = &m_neq[(b * R + i) * H];
            for (int64_t k = 0; k < H; ++k) me[k] = lerp(mn[k], me[k], a);
          }
      // phi_h: hidden = silu(W [h_i, m_i] + b); h'_i = h_i + W_h hidden + b_h.
      {
        const std::vector<T> from_h = transposed(w[kHiddenIn], H, 2 * H, 0, H),
                             from_m = transposed(w[kHiddenIn], H, 2 * H, H, H),
                             node_t = transposed(w[kNodeOut], H, H, 0, H);
        dense_receivers(h.data(), B, N, R, H, H, from_h.data(), w[kHiddenInBias], H, hidden.data());
        dense(message, B * R, H, H, from_m.data(), static_cast<const T*>(nullptr), H, hidden.data(), true);
        silu_inplace(hidden.data(), B * R * H);
        dense(hidden.data(), B * R, H, H, node_t.data(), w[kNodeOutBias], H, h_new.data());
      }
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i) {
          const T* hi = &h[(b * N + i) * H];
          T* hn = &h_new[(b * R + i) * H];
          for (int64_t k = 0; k < H; ++k) hn[k] += hi[k];
        }
      if (coords) {
        const bool egnn = f[kEgnn], gains = eq && w[kVectorIn] != nullptr && V > 0;
        if (eq && !egnn) {
          scale.resize(B * R);
          mlp(message, B, R, R, w[kScaleIn], w[kScaleInBias], w[kScaleOut], w[kScaleOutBias], 1, scale.data());
        }
        if (gains) {
          gain.resize(B * R * V);
          mlp(h.data(), B, N, R, w[kVectorIn], w[kVectorInBias], w[kVectorOut], w[kVectorOutBias], V, gain.data());
        }
        if (neq) {
          u_p.resize(B * R * 2);
          const std::vector<T> coord_t = transposed(w[kCoordOut], 2, H, 0, H);
          dense(hidden.data(), B * R, H, H, coord_t.data(), w[kCoordOutBias], 2, u_p.data());
        }
        for (int64_t b = 0; b < B; ++b)
          for (int64_t i = 0; i < R; ++i) {
            const int64_t bi = b * R + i, node = b * N + i;
            for (int64_t c = 0; c < 2; ++c) {
              T value = T(0);
              if (eq) {
                if (egnn)
                  value = u[node * 2 + c] + pair[bi * 2 + c] / std::max(receiver_neighbours(b, i), T(1));
                else
                  value = u[node * 2 + c] * scale[bi] + pair[bi * 2 + c];
                if (gains) {
                  T sum = T(0);
                  for (int64_t k = 0; k < V; ++k) sum += gain[bi * V + k] * vectors[(node * V + k) * 2 + c];
                  value += sum;
                }
              }
              if (eq && neq)
                value = lerp(u_p[bi * 2 + c], value, receiver_alpha(b, i));
              else if (neq)
                value = u_p[bi * 2 + c];
              u_new[bi * 2 + c] = value;
            }
          }
      }
      if (l == L - 1) {
        std::copy(h_new.begin(), h_new.begin() + B * R * H, h_out);
        if (u_out && coords) std::copy(u_new.begin(), u_new.begin() + B * R * 2, u_out);
      } else {  // only the last layer may have fewer receivers than nodes
        h.swap(h_new);
        if (coords) u.swap(u_new);
      }
    }
  }
};

}  // namespace

#define EXPORT_NETWORK(T, SUFFIX)                                                                             \
  extern "C" void network_forward_##SUFFIX(const T* const* weights, const int64_t* flags, const T* embedding,  \
                                           const T* embedding_bias, const T* positions, const T* vectors,     \
                                           const T* features, const T* alpha, double alpha_constant,          \
                                           const T* mask, const T* neighbours, T* h_out, T* u_out, int64_t B, \
                                           int64_t N, int64_t F, int64_t V, int64_t H, int64_t L,             \
                                           int n_threads) {                                                   \
    const Network<T> net{weights, flags,      embedding,        embedding_bias, positions, vectors, features, \
                         alpha,   mask,       neighbours,       T(alpha_constant), B,      N,       F,        \
                         V,       H,          L,                n_threads};                                   \
    net.run(h_out, u_out);                                                                                    \
  }

EXPORT_NETWORK(float, f32)
EXPORT_NETWORK(double, f64)
