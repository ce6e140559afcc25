// The native kernels as PyTorch operators, in the namespace sb3_penguin (torch.library):
//   edge_forward, edge_backward        the edge block (edge_messages.cpp)
//   network_forward, network_backward  a whole GraphNetwork (graph_network.cpp)
//   network_inference                  a rollout step of a GraphNetwork: its symmetry score, the
//                                      network and its head, without gradients
//   slot_names, flag_names             the names of the network's parameter slots and layer flags
//   isa                                the instruction set the kernels were compiled for
// The operators take CPU float32/float64 tensors of one dtype, make them contiguous and check the
// shapes they read. Their fake implementations and autograd formulas are registered from Python
// (sb3_penguin/edge_kernel.py, sb3_penguin/network_kernel.py). The backward operators have no
// autograd formula of their own: a second derivative raises.
#include <ATen/Dispatch.h>
#include <ATen/core/Tensor.h>
#include <ATen/ops/empty.h>
#include <ATen/ops/empty_like.h>
#include <ATen/ops/from_blob.h>
#include <torch/library.h>

#include <mutex>
#include <new>
#include <optional>
#include <string>
#include <tuple>
#include <unordered_map>
#include <vector>

#include "graph_network.cpp"

namespace {

using OptionalTensor = std::optional<at::Tensor>;

void check_floating_cpu(const at::Tensor& t, const char* name) {
  TORCH_CHECK(t.device().is_cpu() && (t.scalar_type() == at::kFloat || t.scalar_type() == at::kDouble), name,
              " must be a CPU float32 or float64 tensor, got ", t.scalar_type(), " on ", t.device());
}

// t of the given shape and of like's dtype on the CPU, contiguous.
at::Tensor input(const at::Tensor& t, const at::Tensor& like, const char* name, at::IntArrayRef shape) {
  TORCH_CHECK(t.device().is_cpu() && t.scalar_type() == like.scalar_type(), name, " must be a CPU ",
              like.scalar_type(), " tensor, got ", t.scalar_type(), " on ", t.device());
  TORCH_CHECK(t.sizes() == shape, name, " has shape ", t.sizes(), ", expected ", shape);
  return t.contiguous();
}

// The same for an optional tensor; an undefined tensor where it is absent.
at::Tensor input(const OptionalTensor& t, const at::Tensor& like, const char* name, at::IntArrayRef shape) {
  return t.has_value() && t->defined() ? input(*t, like, name, shape) : at::Tensor();
}

template <typename T>
const T* data(const at::Tensor& t) {
  return t.defined() ? t.const_data_ptr<T>() : nullptr;
}

// An empty tensor that stands for an absent output (an operator returns a fixed number of tensors).
at::Tensor absent(const at::Tensor& like) { return at::empty({0}, like.options()); }

// ---------------------------------------------------------------------------------------------
// The edge block
// ---------------------------------------------------------------------------------------------

// The edge block's inputs, contiguous and checked, with W_g and W_m also transposed.
struct EdgeInputs {
  at::Tensor r, s, u, we, mask, wg, wgt, bg, wo, wm, wmt, bm;
  int64_t B, R, N, H, G;
  double bound;

  EdgeInputs(const at::Tensor& receivers, const at::Tensor& senders, const OptionalTensor& positions,
             const OptionalTensor& distance_weight, const OptionalTensor& edge_mask,
             const OptionalTensor& gate_weight, const OptionalTensor& gate_bias, const OptionalTensor& gate_out,
             const OptionalTensor& message_weight, const OptionalTensor& message_bias, double distance_bound)
      : bound(distance_bound) {
    check_floating_cpu(receivers, "receivers");
    TORCH_CHECK(receivers.dim() == 3 && senders.dim() == 3, "receivers and senders must be (batch, nodes, width)");
    r = receivers.contiguous();
    B = r.size(0), R = r.size(1), H = r.size(2), N = senders.size(1);
    TORCH_CHECK(R <= N && H <= kMaxWidth, "need receivers <= senders and width <= ", kMaxWidth);
    s = input(senders, r, "senders", {B, N, H});
    u = input(positions, r, "positions", {B, N, 2});
    we = input(distance_weight, r, "distance_weight", {H});
    TORCH_CHECK(u.defined() == we.defined(), "positions and distance_weight must be given together");
    mask = input(edge_mask, r, "edge_mask", {B, R, N});
    G = gate_weight.has_value() && gate_weight->defined() ? gate_weight->size(0) : 0;
    TORCH_CHECK(G <= kMaxWidth, "gate width must be at most ", kMaxWidth);
    wg = input(gate_weight, r, "gate_weight", {G, H});
    bg = input(gate_bias, r, "gate_bias", {G});
    wo = input(gate_out, r, "gate_out", {G});
    TORCH_CHECK(wg.defined() == bg.defined() && wg.defined() == wo.defined(),
                "gate_weight, gate_bias and gate_out must be given together");
    TORCH_CHECK(!wg.defined() || u.defined(), "a gate needs positions");
    wm = input(message_weight, r, "message_weight", {H, H});
    bm = input(message_bias, r, "message_bias", {H});
    TORCH_CHECK(wm.defined() == bm.defined(), "message_weight and message_bias must be given together");
    if (wg.defined()) wgt = wg.t().contiguous();
    if (wm.defined()) wmt = wm.t().contiguous();
  }

  bool gated() const { return wg.defined(); }
  bool second_layer() const { return wm.defined(); }

  // The kernel's arguments; the forward reads only the transposed W_g and W_m.
  template <typename T>
  Args<T> args(bool backward) const {
    return Args<T>{data<T>(r),    data<T>(s),
                   data<T>(u),    we.defined() ? data<T>(we) : zeros<T>(),
                   data<T>(mask), backward ? data<T>(wg) : nullptr,
                   data<T>(wgt),  data<T>(bg),
                   data<T>(wo),   backward ? data<T>(wm) : nullptr,
                   data<T>(wmt),  data<T>(bm),
                   B,             R,
                   N,             H,
                   G,             T(bound * bound)};
  }
};

std::tuple<at::Tensor, at::Tensor> edge_forward_op(
    const at::Tensor& receivers, const at::Tensor& senders, const OptionalTensor& positions,
    const OptionalTensor& distance_weight, const OptionalTensor& edge_mask, const OptionalTensor& gate_weight,
    const OptionalTensor& gate_bias, const OptionalTensor& gate_out, const OptionalTensor& message_weight,
    const OptionalTensor& message_bias, double distance_bound, int64_t threads) {
  TORCH_CHECK(threads >= 1, "threads must be positive, got ", threads);
  const EdgeInputs in(receivers, senders, positions, distance_weight, edge_mask, gate_weight, gate_bias, gate_out,
                      message_weight, message_bias, distance_bound);
  at::Tensor summed = at::empty({in.B, in.R, in.H}, in.r.options());
  at::Tensor pair = at::empty({in.B, in.R, in.gated() ? 2 : 0}, in.r.options());
  AT_DISPATCH_FLOATING_TYPES(in.r.scalar_type(), "edge_forward", [&] {
    FlushDenormals flush;  // the calling thread's part
    forward<scalar_t>(in.args<scalar_t>(false), summed.mutable_data_ptr<scalar_t>(),
                      in.gated() ? pair.mutable_data_ptr<scalar_t>() : nullptr, static_cast<int>(threads));
  });
  return {summed, pair};
}

// Gradients of receivers, senders, positions, distance_weight, the gate's three and the second
// layer's two; an empty tensor for each that is absent (positions: or not asked for).
using EdgeGrads = std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor,
                             at::Tensor, at::Tensor>;

EdgeGrads edge_backward_op(const at::Tensor& grad_summed, const OptionalTensor& grad_pair,
                           const at::Tensor& receivers, const at::Tensor& senders, const OptionalTensor& positions,
                           const OptionalTensor& distance_weight, const OptionalTensor& edge_mask,
                           const OptionalTensor& gate_weight, const OptionalTensor& gate_bias,
                           const OptionalTensor& gate_out, const OptionalTensor& message_weight,
                           const OptionalTensor& message_bias, double distance_bound, bool positions_grad,
                           int64_t threads) {
  TORCH_CHECK(threads >= 1, "threads must be positive, got ", threads);
  const EdgeInputs in(receivers, senders, positions, distance_weight, edge_mask, gate_weight, gate_bias, gate_out,
                      message_weight, message_bias, distance_bound);
  const at::Tensor gy = input(grad_summed, in.r, "grad_summed", {in.B, in.R, in.H});
  // Without a gradient of the pair sum the gate contributes none.
  const at::Tensor gpair = in.gated() ? input(grad_pair, in.r, "grad_pair", {in.B, in.R, 2}) : at::Tensor();
  auto grad_of = [&](const at::Tensor& t, bool wanted) {
    return wanted && t.defined() ? at::empty_like(t) : absent(in.r);
  };
  const bool with_positions = positions_grad && in.u.defined();
  EdgeGrads grads{at::empty_like(in.r), at::empty_like(in.s), grad_of(in.u, with_positions), grad_of(in.we, true),
                  grad_of(in.wg, true),  grad_of(in.bg, true),  grad_of(in.wo, true),           grad_of(in.wm, true),
                  grad_of(in.bm, true)};
  auto& [gr, gs, gu, gwe, gwg, gbg, gwo, gwm, gbm] = grads;
  AT_DISPATCH_FLOATING_TYPES(in.r.scalar_type(), "edge_backward", [&] {
    using T = scalar_t;
    FlushDenormals flush;  // the calling thread's part
    const bool gated = in.gated(), second = in.second_layer();
    backward<T>(in.args<T>(true), gy.const_data_ptr<T>(), data<T>(gpair), gr.mutable_data_ptr<T>(),
                gs.mutable_data_ptr<T>(), with_positions ? gu.mutable_data_ptr<T>() : nullptr,
                in.we.defined() ? gwe.mutable_data_ptr<T>() : nullptr, gated ? gwg.mutable_data_ptr<T>() : nullptr,
                gated ? gbg.mutable_data_ptr<T>() : nullptr, gated ? gwo.mutable_data_ptr<T>() : nullptr,
                second ? gwm.mutable_data_ptr<T>() : nullptr, second ? gbm.mutable_data_ptr<T>() : nullptr,
                static_cast<int>(threads));
  });
  return grads;
}

// ---------------------------------------------------------------------------------------------
// The whole network
// ---------------------------------------------------------------------------------------------

// Tapes whose graph is gone, up to kFreeTapes of each size, for the next forward: a fresh tensor of
// a few MB would be fresh pages from the kernel every time (page faults and zeroing).
constexpr size_t kFreeTapes = 4;
constexpr std::align_val_t kTapeAlignment{64};

class TapePool {
 public:
  void* take(size_t bytes) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto found = free_.find(bytes);
      if (found != free_.end()) {
        void* block = found->second;
        free_.erase(found);
        return block;
      }
    }
    return ::operator new(bytes, kTapeAlignment);
  }
  void give(void* block, size_t bytes) {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (free_.count(bytes) < kFreeTapes) {
        free_.emplace(bytes, block);
        return;
      }
    }
    ::operator delete(block, kTapeAlignment);
  }

 private:
  std::mutex mutex_;
  std::unordered_multimap<size_t, void*> free_;
};

at::Tensor new_tape(int64_t numel, const at::TensorOptions& options) {
  // Never destroyed: autograd may free a tape during interpreter shutdown, after static destructors.
  static TapePool* const pool = new TapePool;
  const size_t bytes = static_cast<size_t>(numel) * options.dtype().itemsize();
  if (bytes == 0) return at::empty({numel}, options);
  return at::from_blob(pool->take(bytes), {numel}, [bytes](void* block) { pool->give(block, bytes); }, options);
}

// The network's parameters and inputs, contiguous and checked. weights[k] is the parameter of
// slot slots[k] (layer slots[k] / kSlots); the slots not named are absent.
struct NetworkInputs {
  std::vector<at::Tensor> weights;
  std::vector<int64_t> slots, flags;
  at::Tensor embedding, embedding_bias, positions, vectors, features, alpha, mask, neighbours;
  double alpha_constant, bound;
  int64_t B, N, F, V, H, L;

  NetworkInputs(at::TensorList weights_, at::IntArrayRef slots_, at::IntArrayRef flags_,
                const at::Tensor& embedding_, const at::Tensor& embedding_bias_, const at::Tensor& positions_,
                const at::Tensor& vectors_, const at::Tensor& features_, const OptionalTensor& alpha_,
                double alpha_constant_, const OptionalTensor& mask_, const OptionalTensor& neighbours_,
                double distance_bound)
      : slots(slots_.vec()), flags(flags_.vec()), alpha_constant(alpha_constant_), bound(distance_bound) {
    check_floating_cpu(positions_, "positions");
    TORCH_CHECK(positions_.dim() == 3 && positions_.size(2) == 2, "positions must be (batch, nodes, 2), got ",
                positions_.sizes());
    TORCH_CHECK(embedding_.dim() == 2 && vectors_.dim() == 4, "embedding must be (H, F), vectors (B, N, V, 2)");
    B = positions_.size(0), N = positions_.size(1), H = embedding_.size(0), F = embedding_.size(1);
    V = vectors_.size(2);
    TORCH_CHECK(H <= kMaxWidth, "hidden width must be at most ", kMaxWidth, ", got ", H);
    positions = positions_.contiguous();
    embedding = input(embedding_, positions, "embedding", {H, F});
    embedding_bias = input(embedding_bias_, positions, "embedding_bias", {H});
    vectors = input(vectors_, positions, "vectors", {B, N, V, 2});
    features = input(features_, positions, "features", {B, N, F});
    alpha = input(alpha_, positions, "alpha", {B, N});
    mask = input(mask_, positions, "mask", {B, N, N});
    neighbours = input(neighbours_, positions, "neighbours", {B, N});
    TORCH_CHECK(!flags.empty() && flags.size() % kFlags == 0, "flags must hold ", int64_t(kFlags),
                " values per layer, got ", flags.size());
    L = static_cast<int64_t>(flags.size()) / kFlags;
    TORCH_CHECK(slots.size() == weights_.size(), "one slot per weight: got ", slots.size(), " slots and ",
                weights_.size(), " weights");
    std::vector<bool> present(L * kSlots, false);
    for (size_t k = 0; k < slots.size(); ++k) {
      const int64_t slot = slots[k];
      TORCH_CHECK(slot >= 0 && slot < L * kSlots && !present[slot], "slot ", slot, " is out of range or repeated");
      present[slot] = true;
      const at::Tensor& w = weights_[k];
      TORCH_CHECK(w.device().is_cpu() && w.scalar_type() == positions.scalar_type() &&
                      w.numel() == slot_size(slot % kSlots, H, H + 2 + 2 * V, V),
                  "the weight of slot ", slot, " does not fit: ", w.scalar_type(), " ", w.sizes());
      weights.push_back(w.contiguous());
    }
    for (int64_t l = 0; l < L; ++l) check_layer(l, present.begin() + l * kSlots);
  }

  // The slots a layer's flags read are present, and the receivers fit.
  void check_layer(int64_t l, std::vector<bool>::const_iterator has) const {
    const int64_t* f = flags.data() + l * kFlags;
    const bool eq = f[kUseEq], neq = f[kUseNeq], coords = f[kCoords], egnn = f[kEgnn];
    TORCH_CHECK(f[kReceivers] >= 1 && f[kReceivers] <= N && (l == L - 1 || f[kReceivers] == N),
                "layer ", l, " has ", f[kReceivers], " receivers (all N but in the last layer)");
    std::vector<int64_t> needed{kHiddenIn, kHiddenInBias, kNodeOut, kNodeOutBias};
    if (eq) needed.insert(needed.end(), {kMsgFirst, kMsgFirstBias, kMsgSecond, kMsgSecondBias});
    if (eq && coords) needed.insert(needed.end(), {kGateIn, kGateInBias, kGateOut});
    if (eq && coords && !egnn) needed.insert(needed.end(), {kScaleIn, kScaleInBias, kScaleOut, kScaleOutBias});
    if (neq) needed.insert(needed.end(), {kNeqFirst, kNeqFirstBias, kNeqSecond, kNeqSecondBias});
    if (neq && coords) needed.insert(needed.end(), {kCoordOut, kCoordOutBias});
    for (const int64_t slot : needed) TORCH_CHECK(has[slot], "layer ", l, " lacks the weight of slot ", slot);
    TORCH_CHECK(has[kVectorIn] == has[kVectorInBias] && has[kVectorIn] == has[kVectorOut] &&
                    has[kVectorIn] == has[kVectorOutBias],
                "layer ", l, " has phi_v in part");
  }

  int64_t receivers() const { return flags[(L - 1) * kFlags + kReceivers]; }
  bool coordinates() const { return flags[(L - 1) * kFlags + kCoords] != 0; }

  // The network over these inputs; table receives the parameter pointers by slot.
  template <typename T>
  Network<T> network(std::vector<const T*>& table) const {
    table.assign(L * kSlots, nullptr);
    for (size_t k = 0; k < slots.size(); ++k) table[slots[k]] = data<T>(weights[k]);
    return Network<T>{table.data(),       flags.data(),  data<T>(embedding), data<T>(embedding_bias),
                      data<T>(positions), data<T>(vectors), data<T>(features), data<T>(alpha),
                      data<T>(mask),      data<T>(neighbours), T(alpha_constant), B,
                      N,                  F,             V,                  H,
                      L,                  T(bound * bound)};
  }
};

std::tuple<at::Tensor, at::Tensor, at::Tensor> network_forward_op(
    at::TensorList weights, at::IntArrayRef slots, at::IntArrayRef flags, const at::Tensor& embedding,
    const at::Tensor& embedding_bias, const at::Tensor& positions, const at::Tensor& vectors,
    const at::Tensor& features, const OptionalTensor& alpha, double alpha_constant, const OptionalTensor& mask,
    const OptionalTensor& neighbours, double distance_bound, bool with_tape, int64_t threads) {
  TORCH_CHECK(threads >= 1, "threads must be positive, got ", threads);
  const NetworkInputs in(weights, slots, flags, embedding, embedding_bias, positions, vectors, features, alpha,
                         alpha_constant, mask, neighbours, distance_bound);
  const auto options = in.positions.options();
  at::Tensor h_out = at::empty({in.B, in.receivers(), in.H}, options);
  at::Tensor u_out = at::empty({in.B, in.receivers(), in.coordinates() ? 2 : 0}, options);
  at::Tensor tape;
  AT_DISPATCH_FLOATING_TYPES(in.positions.scalar_type(), "network_forward", [&] {
    using T = scalar_t;
    std::vector<const T*> table;
    const Network<T> net = in.network(table);
    tape = with_tape ? new_tape(in.B * net.tape_per_graph(), options) : absent(in.positions);
    if (with_tape) net.clear_unwritten(tape.mutable_data_ptr<T>());
    FlushDenormals flush;  // the calling thread's part
    network_forward(net, with_tape ? tape.mutable_data_ptr<T>() : nullptr, h_out.mutable_data_ptr<T>(),
                    in.coordinates() ? u_out.mutable_data_ptr<T>() : nullptr, static_cast<int>(threads));
  });
  return {h_out, u_out, tape};
}

// v * b tanh(|v| / b) / |v| for each of the n 2-vectors of v, in place, with |v| at least norm_eps
// (sb3_penguin.bounds.radial_squash).
template <typename T>
void radial_squash(T* v, int64_t n, T bound, T norm_eps) {
  for (int64_t k = 0; k < n; ++k) {
    T* x = v + 2 * k;
    const T norm = std::sqrt(std::max(x[0] * x[0] + x[1] * x[1], norm_eps * norm_eps));
    const T scale = bound * std::tanh(norm / bound) / norm;
    x[0] *= scale;
    x[1] *= scale;
  }
}

// The Equivariance Estimator's alpha of every node: eps + (1 - 2 eps) sigmoid(phi_alpha([f, x]))
// with phi_alpha = Linear(F + 2, A) -> SiLU -> Linear(A, 1) (sb3_penguin.layers.EquivarianceEstimator).
template <typename T>
void estimator_alpha(const T* features, const T* positions, int64_t rows, int64_t F, const at::Tensor& w1,
                     const at::Tensor& b1, const at::Tensor& w2, const at::Tensor& b2, T eps, T* alpha) {
  const int64_t A = w1.size(0), in = F + 2;
  Buffer<T> x(rows * in), hidden(rows * A);
  for (int64_t r = 0; r < rows; ++r) {
    std::copy(features + r * F, features + (r + 1) * F, &x[r * in]);
    std::copy(positions + 2 * r, positions + 2 * r + 2, &x[r * in + F]);
  }
  const Buffer<T> w1t = transposed(w1.const_data_ptr<T>(), A, in, 0, in);
  dense(x.data(), rows, in, in, w1t.data(), b1.const_data_ptr<T>(), A, hidden.data());
  silu_inplace(hidden.data(), rows * A);
  const T *w = w2.const_data_ptr<T>(), bias = *b2.const_data_ptr<T>();
  for (int64_t r = 0; r < rows; ++r) {
    T logit = 0;
    for (int64_t k = 0; k < A; ++k) logit += w[k] * hidden[r * A + k];
    alpha[r] = eps + (T(1) - T(2) * eps) * sigmoid(logit + bias);
  }
}

// A rollout step of one network, without a tape: the positions radially squashed to
// position_bound (if > 0; the value network's value_position_bound), alpha from the estimator's
// four tensors (W1, b1, W2, b2; none: alpha_constant), the network, and node 0's output: h^L_0
// through the head Linear if given, else u^L_0 squashed to output_bound (if > 0; the action
// bound), else h^L_0. Returns the output (B, D) and alpha (B, N) (empty without the estimator).
std::tuple<at::Tensor, at::Tensor> network_inference_op(
    at::TensorList weights, at::IntArrayRef slots, at::IntArrayRef flags, const at::Tensor& embedding,
    const at::Tensor& embedding_bias, const at::Tensor& positions, const at::Tensor& vectors,
    const at::Tensor& features, at::TensorList estimator, double estimator_eps, double alpha_constant,
    const OptionalTensor& mask, const OptionalTensor& neighbours, double distance_bound, double position_bound,
    const OptionalTensor& head_weight, const OptionalTensor& head_bias, double output_bound, double norm_eps,
    int64_t threads) {
  TORCH_CHECK(threads >= 1, "threads must be positive, got ", threads);
  check_floating_cpu(positions, "positions");
  TORCH_CHECK(positions.dim() == 3 && positions.size(2) == 2 && features.dim() == 3,
              "positions must be (batch, nodes, 2) and features (batch, nodes, F)");
  const int64_t B = positions.size(0), N = positions.size(1), F = features.size(2);
  at::Tensor points = position_bound > 0 ? positions.clone(at::MemoryFormat::Contiguous) : positions.contiguous();
  const at::Tensor feats = input(features, points, "features", {B, N, F});
  TORCH_CHECK(estimator.empty() || estimator.size() == 4, "the estimator is (W1, b1, W2, b2) or nothing, got ",
              estimator.size(), " tensors");
  std::vector<at::Tensor> est;
  if (!estimator.empty()) {
    const int64_t A = estimator[0].size(0);
    est = {input(estimator[0], points, "estimator W1", {A, F + 2}), input(estimator[1], points, "estimator b1", {A}),
           input(estimator[2], points, "estimator W2", {1, A}), input(estimator[3], points, "estimator b2", {1})};
  }
  at::Tensor alpha = est.empty() ? absent(points) : at::empty({B, N}, points.options());
  AT_DISPATCH_FLOATING_TYPES(points.scalar_type(), "network_inference_inputs", [&] {
    using T = scalar_t;
    FlushDenormals flush;
    if (position_bound > 0) radial_squash(points.mutable_data_ptr<T>(), B * N, T(position_bound), T(norm_eps));
    if (!est.empty())
      estimator_alpha(feats.const_data_ptr<T>(), points.const_data_ptr<T>(), B * N, F, est[0], est[1], est[2],
                      est[3], T(estimator_eps), alpha.mutable_data_ptr<T>());
  });
  const NetworkInputs in(weights, slots, flags, embedding, embedding_bias, points, vectors, feats,
                         est.empty() ? OptionalTensor() : OptionalTensor(alpha), alpha_constant, mask, neighbours,
                         distance_bound);
  const int64_t R = in.receivers(), H = in.H;
  const bool head = head_weight.has_value() && head_weight->defined();
  const int64_t D = head ? head_weight->size(0) : in.coordinates() ? 2 : H;
  const at::Tensor hw = head ? input(head_weight, points, "head_weight", {D, H}) : at::Tensor();
  const at::Tensor hb = head ? input(head_bias, points, "head_bias", {D}) : at::Tensor();
  at::Tensor h_out = at::empty({B, R, H}, points.options());
  at::Tensor u_out = at::empty({B, R, in.coordinates() ? 2 : 0}, points.options());
  at::Tensor out = at::empty({B, D}, points.options());
  AT_DISPATCH_FLOATING_TYPES(points.scalar_type(), "network_inference", [&] {
    using T = scalar_t;
    std::vector<const T*> table;
    const Network<T> net = in.network(table);
    FlushDenormals flush;
    network_forward(net, static_cast<T*>(nullptr), h_out.mutable_data_ptr<T>(),
                    in.coordinates() ? u_out.mutable_data_ptr<T>() : nullptr, static_cast<int>(threads));
    const T *h = h_out.const_data_ptr<T>(), *u = u_out.const_data_ptr<T>();
    T* y = out.mutable_data_ptr<T>();
    if (head) {
      const Buffer<T> wt = transposed(hw.const_data_ptr<T>(), D, H, 0, H);
      dense(h, B, H, R * H, wt.data(), hb.const_data_ptr<T>(), D, y);
    } else {
      const int64_t stride = R * D;  // node 0 of each graph's receivers
      const T* src = in.coordinates() ? u : h;
      for (int64_t b = 0; b < B; ++b) std::copy(src + b * stride, src + b * stride + D, y + b * D);
      if (in.coordinates() && output_bound > 0) radial_squash(y, B, T(output_bound), T(norm_eps));
    }
  });
  return {out, alpha};
}

// Gradients of the weights (as listed), the embedding's weight and bias, and alpha (empty without).
using NetworkGrads = std::tuple<std::vector<at::Tensor>, at::Tensor, at::Tensor, at::Tensor>;

NetworkGrads network_backward_op(const at::Tensor& grad_h, const OptionalTensor& grad_u, const at::Tensor& tape,
                                 at::TensorList weights, at::IntArrayRef slots, at::IntArrayRef flags,
                                 const at::Tensor& embedding, const at::Tensor& embedding_bias,
                                 const at::Tensor& positions, const at::Tensor& vectors, const at::Tensor& features,
                                 const OptionalTensor& alpha, double alpha_constant, const OptionalTensor& mask,
                                 const OptionalTensor& neighbours, double distance_bound, int64_t threads) {
  TORCH_CHECK(threads >= 1, "threads must be positive, got ", threads);
  const NetworkInputs in(weights, slots, flags, embedding, embedding_bias, positions, vectors, features, alpha,
                         alpha_constant, mask, neighbours, distance_bound);
  const at::Tensor dh = input(grad_h, in.positions, "grad_h", {in.B, in.receivers(), in.H});
  const at::Tensor du = in.coordinates() ? input(grad_u, in.positions, "grad_u", {in.B, in.receivers(), 2})
                                         : at::Tensor();
  std::vector<at::Tensor> grads;
  for (const at::Tensor& w : in.weights) grads.push_back(at::empty_like(w));
  at::Tensor grad_embedding = at::empty_like(in.embedding), grad_embedding_bias = at::empty_like(in.embedding_bias);
  at::Tensor grad_alpha = in.alpha.defined() ? at::empty_like(in.alpha) : absent(in.positions);
  AT_DISPATCH_FLOATING_TYPES(in.positions.scalar_type(), "network_backward", [&] {
    using T = scalar_t;
    std::vector<const T*> table;
    const Network<T> net = in.network(table);
    const at::Tensor taped = input(tape, in.positions, "tape", {in.B * net.tape_per_graph()});
    std::vector<T*> grad_table(in.L * kSlots, nullptr);
    for (size_t k = 0; k < in.slots.size(); ++k) grad_table[in.slots[k]] = grads[k].mutable_data_ptr<T>();
    FlushDenormals flush;  // the calling thread's part
    network_backward(net, taped.const_data_ptr<T>(), dh.const_data_ptr<T>(), data<T>(du), grad_table.data(),
                     grad_embedding.mutable_data_ptr<T>(), grad_embedding_bias.mutable_data_ptr<T>(),
                     in.alpha.defined() ? grad_alpha.mutable_data_ptr<T>() : nullptr, static_cast<int>(threads));
  });
  return {grads, grad_embedding, grad_embedding_bias, grad_alpha};
}

#define SB3P_NAME(name, text) text,
std::vector<std::string> slot_names() { return {SB3P_SLOTS(SB3P_NAME)}; }
std::vector<std::string> flag_names() { return {SB3P_FLAGS(SB3P_NAME)}; }
#undef SB3P_NAME

// The instruction set the kernels were compiled for (-march=native picks the machine's).
std::string isa() {
#if defined(__AVX512F__)
  return "avx512f";
#elif defined(__AVX2__) && defined(__FMA__)
  return "avx2+fma";
#elif defined(__ARM_NEON)
  return "neon";
#else
  return "generic";
#endif
}

}  // namespace

TORCH_LIBRARY(sb3_penguin, m) {
  const std::vector<at::Tag> tags{at::Tag::pt2_compliant_tag};  // opcheck-tested (tests/)
  m.def(
      "edge_forward(Tensor receivers, Tensor senders, Tensor? positions, Tensor? distance_weight, "
      "Tensor? edge_mask, Tensor? gate_weight, Tensor? gate_bias, Tensor? gate_out, Tensor? message_weight, "
      "Tensor? message_bias, float distance_bound, int threads) -> (Tensor summed, Tensor pair)",
      tags);
  m.def(
      "edge_backward(Tensor grad_summed, Tensor? grad_pair, Tensor receivers, Tensor senders, "
      "Tensor? positions, Tensor? distance_weight, Tensor? edge_mask, Tensor? gate_weight, Tensor? gate_bias, "
      "Tensor? gate_out, Tensor? message_weight, Tensor? message_bias, float distance_bound, "
      "bool positions_grad, int threads) -> (Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, Tensor, "
      "Tensor)",
      tags);
  m.def(
      "network_forward(Tensor[] weights, int[] slots, int[] flags, Tensor embedding, Tensor embedding_bias, "
      "Tensor positions, Tensor vectors, Tensor features, Tensor? alpha, float alpha_constant, Tensor? mask, "
      "Tensor? neighbours, float distance_bound, bool with_tape, int threads) -> (Tensor h, Tensor u, "
      "Tensor tape)",
      tags);
  m.def(
      "network_backward(Tensor grad_h, Tensor? grad_u, Tensor tape, Tensor[] weights, int[] slots, "
      "int[] flags, Tensor embedding, Tensor embedding_bias, Tensor positions, Tensor vectors, "
      "Tensor features, Tensor? alpha, float alpha_constant, Tensor? mask, Tensor? neighbours, "
      "float distance_bound, int threads) -> (Tensor[], Tensor, Tensor, Tensor)",
      tags);
  m.def(
      "network_inference(Tensor[] weights, int[] slots, int[] flags, Tensor embedding, Tensor embedding_bias, "
      "Tensor positions, Tensor vectors, Tensor features, Tensor[] estimator, float estimator_eps, "
      "float alpha_constant, Tensor? mask, Tensor? neighbours, float distance_bound, float position_bound, "
      "Tensor? head_weight, Tensor? head_bias, float output_bound, float norm_eps, int threads) -> (Tensor out, "
      "Tensor alpha)",
      tags);
  m.def("slot_names() -> str[]", &slot_names);
  m.def("flag_names() -> str[]", &flag_names);
  m.def("isa() -> str", &isa);
}

TORCH_LIBRARY_IMPL(sb3_penguin, CPU, m) {
  m.impl("edge_forward", &edge_forward_op);
  m.impl("edge_backward", &edge_backward_op);
  m.impl("network_forward", &network_forward_op);
  m.impl("network_backward", &network_backward_op);
  m.impl("network_inference", &network_inference_op);
}
