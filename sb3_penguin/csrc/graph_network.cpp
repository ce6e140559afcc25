// A whole GraphNetwork (sb3_penguin/networks.py) in one call, forward and backward, for float and
// double: the embedding and every PartiallyEquivariantLayer, with the edge block of
// edge_messages.cpp. The forward keeps what the backward needs in a tape; with gradients off it
// runs without one (rollouts, evaluation, predict), where PyTorch would spend most of the time
// dispatching small ops. ops.cpp makes both PyTorch operators; the tests hold them equal to the
// PyTorch layers in float64 (tests/test_network_kernel.py).
#include "edge_messages.cpp"

#include <unordered_map>
#if defined(__AVX512F__) || defined(__AVX2__)
#include <immintrin.h>
#endif

namespace {

// Freed blocks are kept, per thread and by size, for the next call: the large temporaries would
// otherwise be fresh pages from the kernel on every call (page faults and zeroing).
inline std::unordered_multimap<size_t, void*>& free_blocks() {
  thread_local std::unordered_multimap<size_t, void*> blocks;
  return blocks;
}

template <typename T>
struct PoolAllocator {
  using value_type = T;
  PoolAllocator() = default;
  template <typename U>
  PoolAllocator(const PoolAllocator<U>&) {}
  T* allocate(size_t n) {
    auto& blocks = free_blocks();
    const auto found = blocks.find(n * sizeof(T));
    if (found == blocks.end()) return static_cast<T*>(::operator new(n * sizeof(T)));
    void* block = found->second;
    blocks.erase(found);
    return static_cast<T*>(block);
  }
  void deallocate(T* p, size_t n) { free_blocks().emplace(n * sizeof(T), p); }
  template <typename U>
  bool operator==(const PoolAllocator<U>&) const {
    return true;
  }
  template <typename U>
  bool operator!=(const PoolAllocator<U>&) const {
    return false;
  }
};

template <typename T>
using Buffer = std::vector<T, PoolAllocator<T>>;

// The parameters of one layer, by slot, as PyTorch holds them: nn.Linear weights (out, in),
// row-major. A slot is null where the layer lacks that part. The native code takes the blocks it
// needs (transposed, and the affine form's gate folded through W_2) on every call, so it always
// reads the parameters' current values. Each slot is named by its parameter's path from the layer
// (sb3_penguin/layers.py; <second>: the edge MLP's second Linear, `out` in the reference form and
// `second` in the affine one): the Python side reads the slots from this list (ops.cpp).
#define SB3P_SLOTS(X)                                                                                  \
  X(kMsgFirst, "phi_m.first.linear.weight")     /* (H, 2H + 1) on [h_i, h_j, |u_i - u_j|^2] */         \
  X(kMsgFirstBias, "phi_m.first.linear.bias")   /* (H) */                                              \
  X(kMsgSecond, "phi_m.<second>.weight")        /* (H, H): per edge (reference form) or per node */    \
  X(kMsgSecondBias, "phi_m.<second>.bias")      /* (H) */                                              \
  X(kGateIn, "phi_u_in.weight")                 /* phi_u first Linear (G, H) */                        \
  X(kGateInBias, "phi_u_in.bias")               /* (G) */                                              \
  X(kGateOut, "phi_u_out.weight")               /* phi_u second Linear (1, G) */                       \
  X(kNeqFirst, "phi_n.first.linear.weight")     /* (H, 2Z) on [h_i, u_i, v_i, h_j, u_j, v_j] */        \
  X(kNeqFirstBias, "phi_n.first.linear.bias")   /* (H) */                                              \
  X(kNeqSecond, "phi_n.<second>.weight")        /* (H, H) */                                           \
  X(kNeqSecondBias, "phi_n.<second>.bias")      /* (H) */                                              \
  X(kHiddenIn, "phi_h_in.0.weight")             /* phi_h first Linear (H, 2H) on [h_i, m_i] */         \
  X(kHiddenInBias, "phi_h_in.0.bias")           /* (H) */                                              \
  X(kNodeOut, "phi_h_node.weight")              /* phi_h's h output (H, H) */                          \
  X(kNodeOutBias, "phi_h_node.bias")            /* (H) */                                              \
  X(kScaleIn, "phi_e.0.weight")                 /* phi_e first Linear (H, H) */                        \
  X(kScaleInBias, "phi_e.0.bias")               /* (H) */                                              \
  X(kScaleOut, "phi_e.2.weight")                /* phi_e second Linear (1, H) */                       \
  X(kScaleOutBias, "phi_e.2.bias")              /* (1) */                                              \
  X(kVectorIn, "phi_v.0.weight")                /* phi_v first Linear (H, H) */                        \
  X(kVectorInBias, "phi_v.0.bias")              /* (H) */                                              \
  X(kVectorOut, "phi_v.2.weight")               /* phi_v second Linear (V, H) */                       \
  X(kVectorOutBias, "phi_v.2.bias")             /* (V) */                                              \
  X(kCoordOut, "phi_h_coord.weight")            /* phi_h's u^p output (2, H) */                        \
  X(kCoordOutBias, "phi_h_coord.bias")          /* (2) */

// Per-layer integers, named for the Python side as the slots are: which branches run, the
// coordinate update, the edge MLP form, and the number of receivers.
#define SB3P_FLAGS(X)                                                        \
  X(kUseEq, "use_eq")        /* the equivariant branch runs */               \
  X(kUseNeq, "use_neq")      /* the non-equivariant branch runs */           \
  X(kCoords, "coordinates")  /* the layer updates the coordinates */         \
  X(kEgnn, "egnn")           /* EGNN's coordinate update (else E2GN2's) */   \
  X(kAffine, "affine")       /* the affine edge MLP form */                  \
  X(kReceivers, "receivers") /* receivers: the first R of the N nodes */

#define SB3P_ENUMERATOR(name, path) name,
enum Slot : int64_t { SB3P_SLOTS(SB3P_ENUMERATOR) kSlots };
enum Flag : int64_t { SB3P_FLAGS(SB3P_ENUMERATOR) kFlags };
#undef SB3P_ENUMERATOR

#if defined(__AVX2__) && !defined(__AVX512F__)
// Lanes [0, n) of a 32-byte vector of 4- or 8-byte values, as AVX's masked loads and stores take
// them (the top bit of each lane).
template <typename T>
inline __m256i lanes_below(int64_t n) {
  if constexpr (sizeof(T) == 4)
    return _mm256_cmpgt_epi32(_mm256_set1_epi32(static_cast<int>(n)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
  else
    return _mm256_cmpgt_epi64(_mm256_set1_epi64x(n), _mm256_setr_epi64x(0, 1, 2, 3));
}
#endif

// The first n < kLanes values at p into a vector (the rest zero), and back: masked loads and
// stores with AVX-512 and AVX2, which neither read nor write past the n values (a byte copy
// elsewhere, which costs more than the products it feeds on these narrow rows).
template <typename T>
inline typename Simd<T>::V load_part(const T* p, int64_t n) {
  using V = typename Simd<T>::V;
#ifdef __AVX512F__
  if constexpr (sizeof(T) == 4 && sizeof(V) == 64) {
    return reinterpret_cast<V>(_mm512_maskz_loadu_ps(static_cast<__mmask16>((1u << n) - 1), p));
  } else if constexpr (sizeof(T) == 8 && sizeof(V) == 64) {
    return reinterpret_cast<V>(_mm512_maskz_loadu_pd(static_cast<__mmask8>((1u << n) - 1), p));
  }
#elif defined(__AVX2__)
  if constexpr (sizeof(T) == 4 && sizeof(V) == 32) {
    return reinterpret_cast<V>(_mm256_maskload_ps(reinterpret_cast<const float*>(p), lanes_below<T>(n)));
  } else if constexpr (sizeof(T) == 8 && sizeof(V) == 32) {
    return reinterpret_cast<V>(_mm256_maskload_pd(reinterpret_cast<const double*>(p), lanes_below<T>(n)));
  }
#endif
  V v{};
  std::memcpy(&v, p, n * sizeof(T));
  return v;
}
template <typename T>
inline void store_part(T* p, typename Simd<T>::V v, int64_t n) {
#ifdef __AVX512F__
  if constexpr (sizeof(T) == 4 && sizeof(v) == 64) {
    _mm512_mask_storeu_ps(p, static_cast<__mmask16>((1u << n) - 1), reinterpret_cast<__m512>(v));
    return;
  } else if constexpr (sizeof(T) == 8 && sizeof(v) == 64) {
    _mm512_mask_storeu_pd(p, static_cast<__mmask8>((1u << n) - 1), reinterpret_cast<__m512d>(v));
    return;
  }
#elif defined(__AVX2__)
  if constexpr (sizeof(T) == 4 && sizeof(v) == 32) {
    _mm256_maskstore_ps(reinterpret_cast<float*>(p), lanes_below<T>(n), reinterpret_cast<__m256>(v));
    return;
  } else if constexpr (sizeof(T) == 8 && sizeof(v) == 32) {
    _mm256_maskstore_pd(reinterpret_cast<double*>(p), lanes_below<T>(n), reinterpret_cast<__m256d>(v));
    return;
  }
#endif
  std::memcpy(p, &v, n * sizeof(T));
}

// Rows of accumulators for nv vectors each that fit the vector registers with one weight row and
// a broadcast (at most 8).
constexpr int64_t rows_in_registers(int64_t nv) {
  return std::max<int64_t>(1, std::min<int64_t>(8, (kRegisters - nv - 1) / nv));
}
// The widest column slice, in vectors, that the register blocks below take at once: 4 with 32
// registers (6 rows of 4), 2 with 16 (6 rows of 2, as in BLIS's 6x16 AVX2 kernel).
constexpr int64_t kSliceVectors = kRegisters >= 32 ? 4 : 2;

// Calls fn(KV, tail) with compile-time KV (whole vectors, at most kSliceVectors) and tail (a
// partial vector) for the column slice [c0, c0 + width) of a row, for every slice of `columns`.
template <typename T, typename F>
void for_column_slices(int64_t columns, F&& fn) {
  constexpr int64_t L = Simd<T>::kLanes, kWide = kSliceVectors * L;
  for (int64_t c0 = 0; c0 < columns; c0 += kWide) {
    const int64_t width = std::min(kWide, columns - c0);
    const int64_t whole = width / L;
    const bool tail = width % L != 0;
    using std::integral_constant;
    using Zero = integral_constant<int64_t, 0>;
    using One = integral_constant<int64_t, 1>;
    using Two = integral_constant<int64_t, 2>;
    using Three = integral_constant<int64_t, 3>;
    using Four = integral_constant<int64_t, 4>;
    using Yes = std::true_type;
    using No = std::false_type;
    switch (2 * whole + tail) {
      case 1: fn(c0, width, Zero{}, Yes{}); break;
      case 2: fn(c0, width, One{}, No{}); break;
      case 3: fn(c0, width, One{}, Yes{}); break;
      case 4: fn(c0, width, Two{}, No{}); break;
      default:
        if constexpr (kSliceVectors >= 4) {
          switch (2 * whole + tail) {
            case 5: fn(c0, width, Two{}, Yes{}); break;
            case 6: fn(c0, width, Three{}, No{}); break;
            case 7: fn(c0, width, Three{}, Yes{}); break;
            case 8: fn(c0, width, Four{}, No{}); break;
            default: break;
          }
        }
    }
  }
}

// y[r] = (accumulate ? y[r] : 0) + W x[r] + b for rows r and the `out` columns of one slice, W
// given transposed as wt (in, out; row stride wt_stride). A block of kRows rows stays in
// registers: KV whole vectors of each output row, and a partial vector for the last out - KV *
// kLanes columns (fewer than a vector).
template <typename T, int64_t KV, bool kTail>
void dense_simd(const T* __restrict__ x, int64_t rows, int64_t in, int64_t x_stride, const T* __restrict__ wt,
                int64_t wt_stride, const T* __restrict__ b, int64_t out, T* __restrict__ y, bool accumulate,
                int64_t y_stride) {
  using S = Simd<T>;
  using V = typename S::V;
  constexpr int64_t L = S::kLanes, NV = KV + (kTail ? 1 : 0), kRows = rows_in_registers(NV);
  const int64_t tail = out - KV * L;
  auto load = [&](const T* p, int64_t v) { return v < KV ? S::load(p + v * L) : load_part(p + v * L, tail); };
  for (int64_t r = 0; r < rows; r += kRows) {
    const int64_t n = std::min(kRows, rows - r);
    V acc[kRows][NV];
    for (int64_t q = 0; q < kRows; ++q)
      for (int64_t v = 0; v < NV; ++v) {
        V init = b ? load(b, v) : V{};
        if (accumulate && q < n) init += load(y + (r + q) * y_stride, v);
        acc[q][v] = init;
      }
    const T* __restrict__ xr = x + r * x_stride;
    if (n == kRows) {
      for (int64_t k = 0; k < in; ++k) {
        V w[NV];
        for (int64_t v = 0; v < NV; ++v) w[v] = load(wt + k * wt_stride, v);
        for (int64_t q = 0; q < kRows; ++q) {
          const T xk = xr[q * x_stride + k];
          for (int64_t v = 0; v < NV; ++v) acc[q][v] += w[v] * xk;
        }
      }
    } else {
      for (int64_t k = 0; k < in; ++k)
        for (int64_t q = 0; q < n; ++q) {
          const T xk = xr[q * x_stride + k];
          for (int64_t v = 0; v < NV; ++v) acc[q][v] += load(wt + k * wt_stride, v) * xk;
        }
    }
    for (int64_t q = 0; q < n; ++q) {
      for (int64_t v = 0; v < KV; ++v) S::store(y + (r + q) * y_stride + v * L, acc[q][v]);
      if (kTail) store_part(y + (r + q) * y_stride + KV * L, acc[q][KV], tail);
    }
  }
}

template <typename T>
void dense(const T* __restrict__ x, int64_t rows, int64_t in, int64_t x_stride, const T* __restrict__ wt,
           const T* __restrict__ b, int64_t out, T* __restrict__ y, bool accumulate = false, int64_t y_stride = -1) {
  if (y_stride < 0) y_stride = out;
  for_column_slices<T>(out, [&](int64_t c0, int64_t width, auto kv, auto tail) {
    dense_simd<T, decltype(kv)::value, decltype(tail)::value>(x, rows, in, x_stride, wt + c0, out, b ? b + c0 : b,
                                                              width, y + c0, accumulate, y_stride);
  });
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
Buffer<T> transposed(const T* w, int64_t out, int64_t ld, int64_t c0, int64_t in) {
  Buffer<T> dst(in * out);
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


// W (out, ld) columns [c0, c0 + in) as a contiguous (out, in) block: the "transposed weight" of
// the map dy -> dy W, i.e. of the backward of x -> W x.
template <typename T>
Buffer<T> block(const T* w, int64_t out, int64_t ld, int64_t c0, int64_t in) {
  Buffer<T> dst(out * in);
  for (int64_t o = 0; o < out; ++o) std::copy(w + o * ld + c0, w + o * ld + c0 + in, &dst[o * in]);
  return dst;
}

// dx (rows, in; row stride dx_stride) += dy (rows, out) W for W's columns [c0, c0 + in).
template <typename T>
void input_grad(const T* dy, int64_t rows, int64_t out, const T* w, int64_t ld, int64_t c0, int64_t in, T* dx,
                int64_t dx_stride) {
  const Buffer<T> wb = block(w, out, ld, c0, in);
  dense(dy, rows, out, out, wb.data(), static_cast<const T*>(nullptr), in, dx, true, dx_stride);
}

// The same for receivers: dx holds all N rows of each graph, dy the first R.
template <typename T>
void input_grad_receivers(const T* dy, int64_t B, int64_t N, int64_t R, int64_t out, const T* w, int64_t ld,
                          int64_t c0, int64_t in, T* dx, int64_t dx_stride) {
  const Buffer<T> wb = block(w, out, ld, c0, in);
  for (int64_t g = 0; g < B; ++g)
    dense(dy + g * R * out, R, out, out, wb.data(), static_cast<const T*>(nullptr), in, dx + g * N * dx_stride, true,
          dx_stride);
}

// dW (out, ld) columns [c0, c0 + in) += dy^T x over rows, for the `in` columns of one slice.
// Rows go in chunks that stay in L1; a block of kOut rows of dW stays in registers (KV whole
// vectors and, where in is not a multiple of kLanes, a partial one each).
template <typename T, int64_t KV, bool kTail>
void weight_grad_simd(const T* __restrict__ dy, int64_t rows, int64_t out, const T* __restrict__ x, int64_t in,
                      int64_t x_stride, T* __restrict__ dw, int64_t ld, int64_t c0) {
  using S = Simd<T>;
  using V = typename S::V;
  constexpr int64_t L = S::kLanes, kChunk = 64, NV = KV + (kTail ? 1 : 0), kOut = rows_in_registers(NV);
  const int64_t tail = in - KV * L;
  auto load = [&](const T* p, int64_t v) { return v < KV ? S::load(p + v * L) : load_part(p + v * L, tail); };
  for (int64_t r0 = 0; r0 < rows; r0 += kChunk) {
    const int64_t n = std::min(kChunk, rows - r0);
    for (int64_t o0 = 0; o0 < out; o0 += kOut) {
      const int64_t m = std::min(kOut, out - o0);
      V acc[kOut][NV];
      for (int64_t p = 0; p < m; ++p)
        for (int64_t v = 0; v < NV; ++v) acc[p][v] = load(dw + (o0 + p) * ld + c0, v);
      if (m == kOut) {
        for (int64_t q = 0; q < n; ++q) {
          const T* __restrict__ xr = x + (r0 + q) * x_stride;
          const T* __restrict__ g = dy + (r0 + q) * out + o0;
          V xv[NV];
          for (int64_t v = 0; v < NV; ++v) xv[v] = load(xr, v);
          for (int64_t p = 0; p < kOut; ++p)
            for (int64_t v = 0; v < NV; ++v) acc[p][v] += xv[v] * g[p];
        }
      } else {
        for (int64_t q = 0; q < n; ++q) {
          const T* __restrict__ xr = x + (r0 + q) * x_stride;
          for (int64_t p = 0; p < m; ++p) {
            const T g = dy[(r0 + q) * out + o0 + p];
            for (int64_t v = 0; v < NV; ++v) acc[p][v] += load(xr, v) * g;
          }
        }
      }
      for (int64_t p = 0; p < m; ++p) {
        T* row = dw + (o0 + p) * ld + c0;
        for (int64_t v = 0; v < KV; ++v) S::store(row + v * L, acc[p][v]);
        if (kTail) store_part(row + KV * L, acc[p][KV], tail);
      }
    }
  }
}

// dW (out, ld) columns [c0, c0 + in) += dy^T x over rows, and db (out) += the column sums of dy.
template <typename T>
void weight_grad(const T* dy, int64_t rows, int64_t out, const T* x, int64_t in, int64_t x_stride, T* dw,
                 int64_t ld, int64_t c0, T* db) {
  if (db)
    for (int64_t r = 0; r < rows; ++r)
      for (int64_t o = 0; o < out; ++o) db[o] += dy[r * out + o];
  if (!dw || in == 0) return;
  for_column_slices<T>(in, [&](int64_t s0, int64_t width, auto kv, auto tail) {
    weight_grad_simd<T, decltype(kv)::value, decltype(tail)::value>(dy, rows, out, x + s0, width, x_stride, dw, ld,
                                                                    c0 + s0);
  });
}

// The same where x is the receivers' rows (the first R of every graph's N).
template <typename T>
void weight_grad_receivers(const T* dy, int64_t B, int64_t N, int64_t R, int64_t out, const T* x, int64_t in,
                           int64_t x_stride, T* dw, int64_t ld, int64_t c0, T* db) {
  if (R == N) return weight_grad(dy, B * N, out, x, in, x_stride, dw, ld, c0, db);
  for (int64_t g = 0; g < B; ++g)
    weight_grad(dy + g * R * out, R, out, x + g * N * x_stride, in, x_stride, dw, ld, c0, db);
}

// d[k] *= silu'(pre[k]) for k < n.
template <typename T>
void times_silu_grad(T* d, const T* pre, int64_t n) {
  using S = Simd<T>;
  int64_t k = 0;
  for (; k + S::kLanes <= n; k += S::kLanes) {
    const typename S::V p = S::load(pre + k), sg = S::sigmoid(p);
    S::store(d + k, S::load(d + k) * (sg * (T(1) + p * (T(1) - sg))));
  }
  for (; k < n; ++k) {
    const T sg = sigmoid(pre[k]);
    d[k] *= sg * (T(1) + pre[k] * (T(1) - sg));
  }
}

// The number of values each parameter slot holds (0 where the layer lacks it).
inline int64_t slot_size(int64_t slot, int64_t H, int64_t Z, int64_t V) {
  switch (slot) {
    case kMsgFirst: return H * (2 * H + 1);
    case kNeqFirst: return H * 2 * Z;
    case kHiddenIn: return H * 2 * H;
    case kMsgSecond: case kGateIn: case kNeqSecond: case kNodeOut: case kScaleIn: case kVectorIn: return H * H;
    case kScaleOut: return H;
    case kScaleOutBias: return 1;
    case kVectorOut: return V * H;
    case kVectorOutBias: return V;
    case kCoordOut: return 2 * H;
    case kCoordOutBias: return 2;
    default: return H;  // the other biases and phi_u's output weight (1, G = H)
  }
}

// What the forward keeps of one layer for the backward, per graph: the arrays below, in order,
// each B rows deep.
template <typename T>
struct LayerTape {
  T *h_in, *u_in, *r_m, *s_m, *y_eq, *m_eq, *pair, *r_n, *s_n, *y_neq, *m_neq, *m, *pre_hid, *hid, *pre_e, *e,
      *pre_v, *g, *u_eq, *u_p;

  static int64_t per_graph(int64_t N, int64_t R, int64_t H, int64_t V) {
    return 3 * N * H + 2 * N + 11 * R * H + R * (2 + 1 + V + 4);
  }
  LayerTape(T* base, int64_t B, int64_t N, int64_t R, int64_t H, int64_t V) {
    T* p = base;
    auto take = [&](int64_t n) {
      T* q = p;
      p += B * n;
      return q;
    };
    h_in = take(N * H), u_in = take(N * 2), r_m = take(R * H), s_m = take(N * H), y_eq = take(R * H);
    m_eq = take(R * H), pair = take(R * 2), r_n = take(R * H), s_n = take(N * H), y_neq = take(R * H);
    m_neq = take(R * H), m = take(R * H), pre_hid = take(R * H), hid = take(R * H), pre_e = take(R * H);
    e = take(R), pre_v = take(R * H), g = take(R * V), u_eq = take(R * 2), u_p = take(R * 2);
  }
};

template <typename T>
struct Network {
  const T* const* weights;  // n_layers * kSlots
  const int64_t* flags;     // n_layers * kFlags
  const T* embedding;       // (H, F)
  const T* embedding_bias;  // (H)
  const T *positions, *vectors, *features, *alpha, *mask, *neighbours;
  T alpha_constant;
  int64_t B, N, F, V, H, L;
  T distance_bound2;  // c^2 of the edge MLPs' distance bound, 0 for none

  int64_t Z() const { return H + 2 + 2 * V; }
  T receiver_alpha(int64_t b, int64_t i) const { return alpha ? alpha[b * N + i] : alpha_constant; }
  T receiver_neighbours(int64_t b, int64_t i) const { return neighbours ? neighbours[b * N + i] : T(N - 1); }
  int64_t receivers(int64_t l) const { return flags[l * kFlags + kReceivers]; }
  int64_t tape_per_graph() const {
    int64_t total = 0;
    for (int64_t l = 0; l < L; ++l) total += LayerTape<T>::per_graph(N, receivers(l), H, V);
    return total;
  }
  LayerTape<T> tape_of(T* tape, int64_t l) const {
    for (int64_t k = 0; k < l; ++k) tape += B * LayerTape<T>::per_graph(N, receivers(k), H, V);
    return LayerTape<T>(tape, B, N, receivers(l), H, V);
  }
  // Zeroes the parts of the tape that the layers do not write (those of a branch or an MLP a layer
  // does not run), so that a tape handed out (an operator's output) depends on the inputs alone.
  void clear_unwritten(T* tape) const {
    for (int64_t l = 0; l < L; ++l) {
      const int64_t* f = flags + l * kFlags;
      const bool eq = f[kUseEq], neq = f[kUseNeq], coords = f[kCoords], egnn = f[kEgnn];
      const bool gains = coords && eq && weights[l * kSlots + kVectorIn] != nullptr && V > 0;
      const int64_t R = f[kReceivers];
      const LayerTape<T> t = tape_of(tape, l);
      auto clear = [&](T* part, int64_t per_graph) { std::fill(part, part + B * per_graph, T(0)); };
      if (!eq) {
        clear(t.r_m, R * H);
        clear(t.s_m, N * H);
        clear(t.y_eq, R * H);
        clear(t.m_eq, R * H);
      }
      if (!neq) {
        clear(t.r_n, R * H);
        clear(t.s_n, N * H);
        clear(t.y_neq, R * H);
        clear(t.m_neq, R * H);
      }
      if (!(coords && eq)) {
        clear(t.pair, R * 2);
        clear(t.u_eq, R * 2);
      }
      if (!(coords && neq)) clear(t.u_p, R * 2);
      if (!(coords && eq && !egnn)) {
        clear(t.pre_e, R * H);
        clear(t.e, R);
      }
      if (!gains) {
        clear(t.pre_v, R * H);
        clear(t.g, R * V);
      }
    }
  }
  // The graphs [b0, b1) of this batch as a batch of their own.
  Network slice(int64_t b0, int64_t b1) const {
    Network part = *this;
    part.positions = positions + b0 * N * 2;
    part.vectors = vectors + b0 * N * V * 2;
    part.features = features + b0 * N * F;
    part.alpha = alpha ? alpha + b0 * N : nullptr;
    part.mask = mask ? mask + b0 * N * N : nullptr;
    part.neighbours = neighbours ? neighbours + b0 * N : nullptr;
    part.B = b1 - b0;
    return part;
  }
  // The receivers' rows of the edge mask, (B, R, N).
  const T* receiver_mask(int64_t R, Buffer<T>& buffer) const {
    if (!mask || R == N) return mask;
    buffer.resize(B * R * N);
    for (int64_t b = 0; b < B; ++b) std::copy(mask + b * N * N, mask + b * N * N + R * N, buffer.begin() + b * R * N);
    return buffer.data();
  }
  // [h, u, v] per node, (B * N, Z).
  Buffer<T> node_inputs(const T* h, const T* u) const {
    const int64_t z_width = Z();
    Buffer<T> z(B * N * z_width);
    for (int64_t row = 0; row < B * N; ++row) {
      T* zr = &z[row * z_width];
      std::copy(h + row * H, h + (row + 1) * H, zr);
      zr[H] = u[row * 2];
      zr[H + 1] = u[row * 2 + 1];
      std::copy(vectors + row * V * 2, vectors + (row + 1) * V * 2, zr + H + 2);
    }
    return z;
  }
  // The gate of the edge kernel, (G, H) row-major and transposed, with its bias: phi_u's first
  // Linear, folded through W_2 in the affine form (the gate acts on W_2 a + b_2 there).
  void gate(const T* const* w, bool affine, Buffer<T>& wg, Buffer<T>& wgt, Buffer<T>& bg) const {
    const T *gate_in = w[kGateIn], *gate_in_bias = w[kGateInBias];
    const T *second = w[kMsgSecond], *second_bias = w[kMsgSecondBias];
    wg.assign(gate_in, gate_in + H * H);
    bg.assign(gate_in_bias, gate_in_bias + H);
    if (affine)
      for (int64_t g = 0; g < H; ++g)
        for (int64_t k = 0; k < H; ++k) {
          T total = T(0);
          for (int64_t m = 0; m < H; ++m) total += gate_in[g * H + m] * second[m * H + k];
          wg[g * H + k] = total;
          bg[g] += gate_in[g * H + k] * second_bias[k];
        }
    wgt = transposed(wg.data(), H, H, 0, H);
  }

  // One edge MLP over every edge: y, the summed messages (before W_2 in the affine form), and m,
  // the message of each receiver (W_2 y + n b_2 in the affine form, y itself in the reference form).
  void edges(const T* r, const T* s, const T* u, const T* we, const T* mask_r, const T* second,
             const T* second_bias, bool affine, const T* const* w, int64_t R, T* y, T* m, T* pair) const {
    const Buffer<T> second_t = transposed(second, H, H, 0, H);
    Buffer<T> wg, wgt, bg;
    const bool gated = pair != nullptr;
    if (gated) gate(w, affine, wg, wgt, bg);
    const Args<T> A{r, s, u, we ? we : zeros<T>(), mask_r, nullptr, gated ? wgt.data() : nullptr,
                    gated ? bg.data() : nullptr, gated ? w[kGateOut] : nullptr, nullptr,
                    affine ? nullptr : second_t.data(), affine ? nullptr : second_bias, B, R, N, H, gated ? H : 0,
                    distance_bound2};
    forward<T>(A, y, pair, 1);
    if (!affine) {
      std::copy(y, y + B * R * H, m);
      return;
    }
    dense(y, B * R, H, H, second_t.data(), static_cast<const T*>(nullptr), H, m);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t i = 0; i < R; ++i) {
        const T n = receiver_neighbours(b, i);
        T* row = m + (b * R + i) * H;
        for (int64_t k = 0; k < H; ++k) row[k] += n * second_bias[k];
      }
  }

  // A width-H Linear -> SiLU -> Linear on rows: keeps the pre-activation in pre.
  void mlp(const T* x, int64_t rows_n, int64_t R, const T* w1, const T* b1, const T* w2, const T* b2,
           int64_t out_dim, T* pre, T* out) const {
    const Buffer<T> w1_t = transposed(w1, H, H, 0, H), w2_t = transposed(w2, out_dim, H, 0, H);
    dense_receivers(x, B, rows_n, R, H, H, w1_t.data(), b1, H, pre);
    Buffer<T> inner(pre, pre + B * R * H);
    silu_inplace(inner.data(), B * R * H);
    dense(inner.data(), B * R, H, H, w2_t.data(), b2, out_dim, out);
  }

  // The forward over this batch, keeping what the backward needs in tape.
  void forward_pass(T* tape, T* h_out, T* u_out) const {
    {
      const LayerTape<T> first = tape_of(tape, 0);
      const Buffer<T> embedding_t = transposed(embedding, H, F, 0, F);
      dense(features, B * N, F, F, embedding_t.data(), embedding_bias, H, first.h_in);
      std::copy(positions, positions + B * N * 2, first.u_in);
    }
    const int64_t z_width = Z();
    Buffer<T> mask_buffer;
    for (int64_t l = 0; l < L; ++l) {
      const T* const* w = weights + l * kSlots;
      const int64_t* f = flags + l * kFlags;
      const bool eq = f[kUseEq], neq = f[kUseNeq], coords = f[kCoords], affine = f[kAffine];
      const int64_t R = f[kReceivers];
      const LayerTape<T> t = tape_of(tape, l);
      const T* mask_l = receiver_mask(R, mask_buffer);
      if (eq) {
        const T* first = w[kMsgFirst];  // (H, 2H + 1)
        const int64_t ld = 2 * H + 1;
        const Buffer<T> receiver_t = transposed(first, H, ld, 0, H), sender_t = transposed(first, H, ld, H, H);
        Buffer<T> distance(H);
        for (int64_t k = 0; k < H; ++k) distance[k] = first[k * ld + 2 * H];
        dense_receivers(t.h_in, B, N, R, H, H, receiver_t.data(), w[kMsgFirstBias], H, t.r_m);
        dense(t.h_in, B * N, H, H, sender_t.data(), static_cast<const T*>(nullptr), H, t.s_m);
        edges(t.r_m, t.s_m, t.u_in, distance.data(), mask_l, w[kMsgSecond], w[kMsgSecondBias], affine, w, R, t.y_eq,
              t.m_eq, coords ? t.pair : nullptr);
      }
      if (neq) {
        const Buffer<T> z = node_inputs(t.h_in, t.u_in);
        const T* first = w[kNeqFirst];  // (H, 2Z)
        const Buffer<T> receiver_t = transposed(first, H, 2 * z_width, 0, z_width),
                             sender_t = transposed(first, H, 2 * z_width, z_width, z_width);
        dense_receivers(z.data(), B, N, R, z_width, z_width, receiver_t.data(), w[kNeqFirstBias], H, t.r_n);
        dense(z.data(), B * N, z_width, z_width, sender_t.data(), static_cast<const T*>(nullptr), H, t.s_n);
        edges(t.r_n, t.s_n, nullptr, nullptr, mask_l, w[kNeqSecond], w[kNeqSecondBias], affine, w, R, t.y_neq,
              t.m_neq, nullptr);
      }
      const T* source = eq ? t.m_eq : t.m_neq;
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i) {
          const int64_t row = (b * R + i) * H;
          if (eq && neq) {
            const T a = receiver_alpha(b, i);
            for (int64_t k = 0; k < H; ++k) t.m[row + k] = lerp(t.m_neq[row + k], t.m_eq[row + k], a);
          } else {
            std::copy(source + row, source + row + H, t.m + row);
          }
        }
      // phi_h: hidden = silu(W [h_i, m_i] + b); h'_i = h_i + W_h hidden + b_h.
      const bool last = l == L - 1;
      T* h_new = last ? h_out : tape_of(tape, l + 1).h_in;
      {
        const Buffer<T> from_h = transposed(w[kHiddenIn], H, 2 * H, 0, H),
                             from_m = transposed(w[kHiddenIn], H, 2 * H, H, H),
                             node_t = transposed(w[kNodeOut], H, H, 0, H);
        dense_receivers(t.h_in, B, N, R, H, H, from_h.data(), w[kHiddenInBias], H, t.pre_hid);
        dense(t.m, B * R, H, H, from_m.data(), static_cast<const T*>(nullptr), H, t.pre_hid, true);
        std::copy(t.pre_hid, t.pre_hid + B * R * H, t.hid);
        silu_inplace(t.hid, B * R * H);
        dense(t.hid, B * R, H, H, node_t.data(), w[kNodeOutBias], H, h_new);
      }
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i) {
          const T* hi = t.h_in + (b * N + i) * H;
          T* hn = h_new + (b * R + i) * H;
          for (int64_t k = 0; k < H; ++k) hn[k] += hi[k];
        }
      if (!coords) {
        if (!last) std::copy(t.u_in, t.u_in + B * N * 2, tape_of(tape, l + 1).u_in);
        continue;
      }
      T* u_new = last ? u_out : tape_of(tape, l + 1).u_in;
      const bool egnn = f[kEgnn], gains = eq && w[kVectorIn] != nullptr && V > 0;
      if (eq && !egnn)
        mlp(t.m, R, R, w[kScaleIn], w[kScaleInBias], w[kScaleOut], w[kScaleOutBias], 1, t.pre_e, t.e);
      if (gains) mlp(t.h_in, N, R, w[kVectorIn], w[kVectorInBias], w[kVectorOut], w[kVectorOutBias], V, t.pre_v, t.g);
      if (neq) {
        const Buffer<T> coord_t = transposed(w[kCoordOut], 2, H, 0, H);
        dense(t.hid, B * R, H, H, coord_t.data(), w[kCoordOutBias], 2, t.u_p);
      }
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i) {
          const int64_t bi = b * R + i, node = b * N + i;
          for (int64_t c = 0; c < 2; ++c) {
            T value = T(0);
            if (eq) {
              if (egnn)
                value = t.u_in[node * 2 + c] + t.pair[bi * 2 + c] / std::max(receiver_neighbours(b, i), T(1));
              else
                value = t.u_in[node * 2 + c] * t.e[bi] + t.pair[bi * 2 + c];
              if (gains) {
                T sum = T(0);
                for (int64_t k = 0; k < V; ++k) sum += t.g[bi * V + k] * vectors[(node * V + k) * 2 + c];
                value += sum;
              }
              t.u_eq[bi * 2 + c] = value;
            }
            if (eq && neq)
              value = lerp(t.u_p[bi * 2 + c], value, receiver_alpha(b, i));
            else if (neq)
              value = t.u_p[bi * 2 + c];
            if (u_new) u_new[bi * 2 + c] = value;
          }
        }
    }
  }

  // The backward of an edge MLP: from dm (the receivers' message gradient) and dpair (null
  // without a gate) to the node terms' gradients dr, ds, the positions' du (accumulated), and the
  // parameter gradients of the first Linear's distance column (dwe), the second Linear and the gate.
  void edges_backward(const T* r, const T* s, const T* u, const T* we, const T* mask_r, const T* y,
                      const T* dm, const T* dpair, bool affine, const T* const* w, T* const* gw, Slot second_slot,
                      Slot second_bias_slot, int64_t R, T* dr, T* ds, T* du, T* dwe) const {
    const T *second = w[second_slot], *second_bias = w[second_bias_slot];
    T *d_second = gw[second_slot], *d_second_bias = gw[second_bias_slot];
    Buffer<T> dy(dm, dm + B * R * H);
    if (affine) {  // m = W_2 y + n b_2
      std::fill(dy.begin(), dy.end(), T(0));
      input_grad(dm, B * R, H, second, H, 0, H, dy.data(), H);
      weight_grad(dm, B * R, H, y, H, H, d_second, H, 0, static_cast<T*>(nullptr));
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i) {
          const T n = receiver_neighbours(b, i);
          for (int64_t k = 0; k < H; ++k) d_second_bias[k] += n * dm[(b * R + i) * H + k];
        }
    }
    const bool gated = dpair != nullptr;
    Buffer<T> wg, wgt, bg, second_t;
    if (gated) gate(w, affine, wg, wgt, bg);
    if (!affine) second_t = transposed(second, H, H, 0, H);
    const Args<T> A{r, s, u, we ? we : zeros<T>(), mask_r, gated ? wg.data() : nullptr,
                    gated ? wgt.data() : nullptr, gated ? bg.data() : nullptr, gated ? w[kGateOut] : nullptr,
                    affine ? nullptr : second, affine ? nullptr : second_t.data(), affine ? nullptr : second_bias,
                    B, R, N, H, gated ? H : 0, distance_bound2};
    Buffer<T> gu(u ? B * N * 2 : 0), gwe(H), gwg(gated ? H * H : 0), gbg(gated ? H : 0), gwo(gated ? H : 0);
    Buffer<T> gwm(affine ? 0 : H * H), gbm(affine ? 0 : H);
    backward<T>(A, dy.data(), dpair, dr, ds, u ? gu.data() : nullptr, we ? gwe.data() : nullptr,
                gated ? gwg.data() : nullptr, gated ? gbg.data() : nullptr, gated ? gwo.data() : nullptr,
                affine ? nullptr : gwm.data(), affine ? nullptr : gbm.data(), 1);
    for (size_t k = 0; k < gu.size(); ++k) du[k] += gu[k];
    if (we)
      for (int64_t k = 0; k < H; ++k) dwe[k] += gwe[k];
    if (!affine) {
      for (int64_t k = 0; k < H * H; ++k) d_second[k] += gwm[k];
      for (int64_t k = 0; k < H; ++k) d_second_bias[k] += gbm[k];
    }
    if (!gated) return;
    T *d_gate_in = gw[kGateIn], *d_gate_in_bias = gw[kGateInBias], *d_gate_out = gw[kGateOut];
    for (int64_t k = 0; k < H; ++k) {
      d_gate_out[k] += gwo[k];
      d_gate_in_bias[k] += gbg[k];
    }
    if (!affine) {
      for (int64_t k = 0; k < H * H; ++k) d_gate_in[k] += gwg[k];
      return;
    }
    // The fold W_g = W_u W_2, b_g = W_u b_2 + b_u: dW_u = dW_g W_2^T + db_g b_2^T,
    // dW_2 += W_u^T dW_g, db_2 += W_u^T db_g.
    const T* gate_in = w[kGateIn];
    for (int64_t g = 0; g < H; ++g)
      for (int64_t m = 0; m < H; ++m) {
        T total = gbg[g] * second_bias[m];
        for (int64_t k = 0; k < H; ++k) total += gwg[g * H + k] * second[m * H + k];
        d_gate_in[g * H + m] += total;
      }
    for (int64_t m = 0; m < H; ++m) {
      for (int64_t k = 0; k < H; ++k) {
        T total = T(0);
        for (int64_t g = 0; g < H; ++g) total += gate_in[g * H + m] * gwg[g * H + k];
        d_second[m * H + k] += total;
      }
      T total = T(0);
      for (int64_t g = 0; g < H; ++g) total += gate_in[g * H + m] * gbg[g];
      d_second_bias[m] += total;
    }
  }

  void backward_pass(const T* tape, const T* dh_out, const T* du_out, T* const* grads, T* grad_embedding,
                     T* grad_embedding_bias, T* dalpha) const {
    const int64_t z_width = Z();
    Buffer<T> mask_buffer;
    const int64_t R_last = receivers(L - 1);
    Buffer<T> dh(dh_out, dh_out + B * R_last * H), du(B * R_last * 2, T(0));
    if (du_out) std::copy(du_out, du_out + B * R_last * 2, du.begin());
    if (dalpha) std::fill(dalpha, dalpha + B * N, T(0));
    for (int64_t l = L - 1; l >= 0; --l) {
      const T* const* w = weights + l * kSlots;
      T* const* gw = grads + l * kSlots;
      const int64_t* f = flags + l * kFlags;
      const bool eq = f[kUseEq], neq = f[kUseNeq], coords = f[kCoords], affine = f[kAffine], egnn = f[kEgnn];
      const int64_t R = f[kReceivers];
      const LayerTape<T> t = tape_of(const_cast<T*>(tape), l);
      const T* mask_l = receiver_mask(R, mask_buffer);
      const bool gains = coords && eq && w[kVectorIn] != nullptr && V > 0;
      Buffer<T> dh_in(B * N * H, T(0)), du_in(B * N * 2, T(0)), dm(B * R * H, T(0)), dhid(B * R * H, T(0));
      Buffer<T> dpair(coords && eq ? B * R * 2 : 0, T(0));
      if (coords) {
        Buffer<T> du_eq(B * R * 2, T(0)), du_p(B * R * 2, T(0)), de(B * R, T(0)), dg(B * R * V, T(0));
        for (int64_t b = 0; b < B; ++b)
          for (int64_t i = 0; i < R; ++i) {
            const int64_t bi = b * R + i, node = b * N + i;
            const T a = receiver_alpha(b, i);
            for (int64_t c = 0; c < 2; ++c) {
              const T d = du[bi * 2 + c];
              if (eq && neq) {
                du_eq[bi * 2 + c] = a * d;
                du_p[bi * 2 + c] = (T(1) - a) * d;
                if (dalpha) dalpha[node] += d * (t.u_eq[bi * 2 + c] - t.u_p[bi * 2 + c]);
              } else if (eq) {
                du_eq[bi * 2 + c] = d;
              } else {
                du_p[bi * 2 + c] = d;
              }
            }
            if (!eq) continue;
            for (int64_t c = 0; c < 2; ++c) {
              const T d = du_eq[bi * 2 + c];
              if (egnn) {
                du_in[node * 2 + c] += d;
                dpair[bi * 2 + c] = d / std::max(receiver_neighbours(b, i), T(1));
              } else {
                de[bi] += d * t.u_in[node * 2 + c];
                du_in[node * 2 + c] += t.e[bi] * d;
                dpair[bi * 2 + c] = d;
              }
              if (gains)
                for (int64_t k = 0; k < V; ++k) dg[bi * V + k] += d * vectors[(node * V + k) * 2 + c];
            }
          }
        if (neq) {
          input_grad(du_p.data(), B * R, 2, w[kCoordOut], H, 0, H, dhid.data(), H);
          weight_grad(du_p.data(), B * R, 2, t.hid, H, H, gw[kCoordOut], H, 0, gw[kCoordOutBias]);
        }
        if (eq && !egnn) {  // phi_e(m): m -> Linear -> SiLU -> Linear -> e
          Buffer<T> dpre(B * R * H, T(0)), act(t.pre_e, t.pre_e + B * R * H);
          silu_inplace(act.data(), B * R * H);
          weight_grad(de.data(), B * R, 1, act.data(), H, H, gw[kScaleOut], H, 0, gw[kScaleOutBias]);
          input_grad(de.data(), B * R, 1, w[kScaleOut], H, 0, H, dpre.data(), H);
          times_silu_grad(dpre.data(), t.pre_e, B * R * H);
          weight_grad(dpre.data(), B * R, H, t.m, H, H, gw[kScaleIn], H, 0, gw[kScaleInBias]);
          input_grad(dpre.data(), B * R, H, w[kScaleIn], H, 0, H, dm.data(), H);
        }
        if (gains) {  // phi_v(h_i): h_i -> Linear -> SiLU -> Linear -> g
          Buffer<T> dpre(B * R * H, T(0)), act(t.pre_v, t.pre_v + B * R * H);
          silu_inplace(act.data(), B * R * H);
          weight_grad(dg.data(), B * R, V, act.data(), H, H, gw[kVectorOut], H, 0, gw[kVectorOutBias]);
          input_grad(dg.data(), B * R, V, w[kVectorOut], H, 0, H, dpre.data(), H);
          times_silu_grad(dpre.data(), t.pre_v, B * R * H);
          weight_grad_receivers(dpre.data(), B, N, R, H, t.h_in, H, H, gw[kVectorIn], H, 0, gw[kVectorInBias]);
          input_grad_receivers(dpre.data(), B, N, R, H, w[kVectorIn], H, 0, H, dh_in.data(), H);
        }
      }
      // h' = h + W_h hidden + b_h, hidden = silu(W [h, m] + b).
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i)
          for (int64_t k = 0; k < H; ++k) dh_in[(b * N + i) * H + k] += dh[(b * R + i) * H + k];
      weight_grad(dh.data(), B * R, H, t.hid, H, H, gw[kNodeOut], H, 0, gw[kNodeOutBias]);
      input_grad(dh.data(), B * R, H, w[kNodeOut], H, 0, H, dhid.data(), H);
      times_silu_grad(dhid.data(), t.pre_hid, B * R * H);
      weight_grad_receivers(dhid.data(), B, N, R, H, t.h_in, H, H, gw[kHiddenIn], 2 * H, 0, gw[kHiddenInBias]);
      weight_grad(dhid.data(), B * R, H, t.m, H, H, gw[kHiddenIn], 2 * H, H, static_cast<T*>(nullptr));
      input_grad_receivers(dhid.data(), B, N, R, H, w[kHiddenIn], 2 * H, 0, H, dh_in.data(), H);
      input_grad(dhid.data(), B * R, H, w[kHiddenIn], 2 * H, H, H, dm.data(), H);
      // m = lerp(m_neq, m_eq, alpha)
      Buffer<T> dm_eq(eq ? B * R * H : 0), dm_neq(neq ? B * R * H : 0);
      for (int64_t b = 0; b < B; ++b)
        for (int64_t i = 0; i < R; ++i) {
          const int64_t row = (b * R + i) * H;
          const T a = eq && neq ? receiver_alpha(b, i) : T(eq ? 1 : 0);
          T da = T(0);
          for (int64_t k = 0; k < H; ++k) {
            if (eq) dm_eq[row + k] = a * dm[row + k];
            if (neq) dm_neq[row + k] = (T(1) - a) * dm[row + k];
            if (eq && neq) da += dm[row + k] * (t.m_eq[row + k] - t.m_neq[row + k]);
          }
          if (eq && neq && dalpha) dalpha[b * N + i] += da;
        }
      if (eq) {
        const T* first = w[kMsgFirst];
        const int64_t ld = 2 * H + 1;
        Buffer<T> distance(H), dr(B * R * H), ds(B * N * H), dwe(H, T(0));
        for (int64_t k = 0; k < H; ++k) distance[k] = first[k * ld + 2 * H];
        edges_backward(t.r_m, t.s_m, t.u_in, distance.data(), mask_l, t.y_eq, dm_eq.data(),
                       coords ? dpair.data() : nullptr, affine, w, gw, kMsgSecond, kMsgSecondBias, R, dr.data(),
                       ds.data(), du_in.data(), dwe.data());
        T* d_first = gw[kMsgFirst];
        for (int64_t k = 0; k < H; ++k) d_first[k * ld + 2 * H] += dwe[k];
        weight_grad_receivers(dr.data(), B, N, R, H, t.h_in, H, H, d_first, ld, 0, gw[kMsgFirstBias]);
        weight_grad(ds.data(), B * N, H, t.h_in, H, H, d_first, ld, H, static_cast<T*>(nullptr));
        input_grad_receivers(dr.data(), B, N, R, H, first, ld, 0, H, dh_in.data(), H);
        input_grad(ds.data(), B * N, H, first, ld, H, H, dh_in.data(), H);
      }
      if (neq) {
        const Buffer<T> z = node_inputs(t.h_in, t.u_in);
        const T* first = w[kNeqFirst];
        const int64_t ld = 2 * z_width;
        Buffer<T> dr(B * R * H), ds(B * N * H), dz(B * N * z_width, T(0));
        edges_backward(t.r_n, t.s_n, nullptr, nullptr, mask_l, t.y_neq, dm_neq.data(), nullptr, affine, w, gw,
                       kNeqSecond, kNeqSecondBias, R, dr.data(), ds.data(), nullptr, nullptr);
        T* d_first = gw[kNeqFirst];
        weight_grad_receivers(dr.data(), B, N, R, H, z.data(), z_width, z_width, d_first, ld, 0, gw[kNeqFirstBias]);
        weight_grad(ds.data(), B * N, H, z.data(), z_width, z_width, d_first, ld, z_width, static_cast<T*>(nullptr));
        input_grad_receivers(dr.data(), B, N, R, H, first, ld, 0, z_width, dz.data(), z_width);
        input_grad(ds.data(), B * N, H, first, ld, z_width, z_width, dz.data(), z_width);
        for (int64_t row = 0; row < B * N; ++row) {
          for (int64_t k = 0; k < H; ++k) dh_in[row * H + k] += dz[row * z_width + k];
          du_in[row * 2] += dz[row * z_width + H];
          du_in[row * 2 + 1] += dz[row * z_width + H + 1];
        }
      }
      dh.swap(dh_in);
      du.swap(du_in);
    }
    // h^0 = W features + b
    weight_grad(dh.data(), B * N, H, features, F, F, grad_embedding, F, 0, grad_embedding_bias);
  }
};

// Splits the batch over threads, each with its own copy of the parameter gradients (summed at
// the end), as the edge kernel does.
template <typename T>
void network_backward(const Network<T>& net, const T* tape, const T* dh_out, const T* du_out, T* const* grads,
                      T* grad_embedding, T* grad_embedding_bias, T* dalpha, int n_threads) {
  const int64_t n = std::max<int64_t>(1, std::min<int64_t>(n_threads, net.B));
  const int64_t Z = net.Z(), per_graph = net.tape_per_graph(), R_last = net.receivers(net.L - 1);
  std::vector<int64_t> sizes(net.L * kSlots, 0), offsets(net.L * kSlots, 0);
  int64_t width = net.H * net.F + net.H;
  for (int64_t k = 0; k < net.L * kSlots; ++k) {
    if (grads[k] == nullptr) continue;
    sizes[k] = slot_size(k % kSlots, net.H, Z, net.V);
    offsets[k] = width;
    width += sizes[k];
  }
  Buffer<T> acc(n * width, T(0));
  parallel(net.B, n, [&](int64_t part, int64_t b0, int64_t b1) {
    if (b0 == b1) return;
    T* base = acc.data() + part * width;
    std::vector<T*> local(net.L * kSlots, nullptr);
    for (int64_t k = 0; k < net.L * kSlots; ++k)
      if (grads[k]) local[k] = base + offsets[k];
    const Network<T> slice = net.slice(b0, b1);
    slice.backward_pass(tape + b0 * per_graph, dh_out + b0 * R_last * net.H, du_out ? du_out + b0 * R_last * 2 : nullptr,
                        local.data(), base, base + net.H * net.F, dalpha ? dalpha + b0 * net.N : nullptr);
  });
  auto reduce = [&](T* out, int64_t offset, int64_t size) {
    for (int64_t x = 0; x < size; ++x) {
      T total = T(0);
      for (int64_t k = 0; k < n; ++k) total += acc[k * width + offset + x];
      out[x] = total;
    }
  };
  reduce(grad_embedding, 0, net.H * net.F);
  reduce(grad_embedding_bias, net.H * net.F, net.H);
  for (int64_t k = 0; k < net.L * kSlots; ++k)
    if (grads[k]) reduce(grads[k], offsets[k], sizes[k]);
}

template <typename T>
void network_forward(const Network<T>& net, T* tape, T* h_out, T* u_out, int n_threads) {
  Buffer<T> local;
  if (tape == nullptr) {  // inference: a tape of our own
    local.resize(net.B * net.tape_per_graph());
    tape = local.data();
  }
  const int64_t n = std::max<int64_t>(1, std::min<int64_t>(n_threads, net.B));
  const int64_t per_graph = net.tape_per_graph(), R_last = net.receivers(net.L - 1);
  parallel(net.B, n, [&](int64_t, int64_t b0, int64_t b1) {
    if (b0 == b1) return;
    net.slice(b0, b1).forward_pass(tape + b0 * per_graph, h_out + b0 * R_last * net.H,
                                   u_out ? u_out + b0 * R_last * 2 : nullptr);
  });
}

}  // namespace
