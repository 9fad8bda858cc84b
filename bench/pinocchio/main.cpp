// main.cpp -- hand-written Pinocchio C++ computed-torque hybrid law against the generated C <p>_ctc.
//
//   pin_ctc MODEL_FILE [--states N] [--repeats R] [--calls C] [--seed S] [--callgrind K]
//
// One program for both tasks: MODEL_FILE (written by bench/pinocchio_baseline.py, read by
// model_io.cpp) names the task, and the program runs that task's instance.
//
// Three C++ variants of the law (all against the same generated <p>_ctc):
//   expert: expert_ctc.hpp: one kinematics pass that the RNEA reuses, a fixed-size Gaussian
//           elimination for S (the strongest baseline: the ratio of the bench is against it);
//   lu, qr: pinocchio_ctc.hpp: the previous baseline: a second rnea() call and Eigen's
//           fixed-size PartialPivLU or HouseholderQR (hybridgen's solver) for S.
// 1. equality: at N random states (q0 + uniform +-0.2 rad, q' uniform +-1 rad/s, references
//    <p>_references(t) at random t in [0, duration]) every variant's torques equal the generated
//    C torques: max_i |u_c - u_pin| / max(1, max_i |u_c|) is printed (max over the states), and
//    every variant returns the generated status;
// 2. heap allocations per call of each law during one extra block;
// 3. (built with -DHG_BENCH only) timing: the laws over 64 precomputed varied states, in
//    interleaved blocks of C calls each (the order rotates), R repeats; the medians (ns per
//    call) and the ratios are printed;
// 4. (HG_BENCH, --callgrind K, run under valgrind --tool=callgrind --collect-atstart=no) each
//    law runs K calls over the same 64 states with collection on, then its counts are dumped
//    under its name: instructions per call, deterministic (bench/pinocchio_baseline.py reads them).
// The last line of stdout is one JSON object with every figure.
#include "model_io.hpp"
#include "tasks.hpp"

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <new>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#ifdef HG_BENCH
#include <chrono>
#if __has_include(<valgrind/callgrind.h>)
#include <valgrind/callgrind.h>
#define HG_HAVE_CALLGRIND 1
#endif
#endif

// ------------------------------------------------------------------ heap allocation counter
// operator new is replaced globally; malloc of this program's own objects (Eigen's aligned_malloc
// is inlined here) is wrapped with the linker's --wrap=malloc (bench/pinocchio_baseline.py).
static long g_allocs = 0;
extern "C" void* __real_malloc(std::size_t n);
extern "C" void* __wrap_malloc(std::size_t n) {
  ++g_allocs;
  return __real_malloc(n);
}
void* operator new(std::size_t n) {
  ++g_allocs;
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }

namespace {

using namespace hgbench;

struct Options {
  int nstates = 200, repeats = 15, calls = 20000, callgrind = 0;
  unsigned long seed = 1;
};

void require(bool ok, const std::string& what) {
  if (!ok) throw std::runtime_error(what);
}

template <class T>
void check_model(const pinocchio::Model& model, const ModelFile& mf) {
  constexpr int N = T::Def::N;
  require(model.nq == N && model.nv == N, "reduced model has nq, nv != " + std::to_string(N));
  require((int)mf.joints.size() == N && (int)mf.q0.size() == N, "joints / q0 of the model file");
  for (int k = 0; k < N; ++k) {
    const auto jid = (pinocchio::JointIndex)(k + 1);
    require(model.names[jid] == mf.joints[k], "joint order: " + model.names[jid] + " != " + mf.joints[k]);
    require(model.joints[jid].idx_q() == k && model.joints[jid].idx_v() == k && model.joints[jid].nq() == 1,
            "joint " + mf.joints[k] + " is not a one-coordinate joint in hybridgen order");
  }
  require(mf.frame == T::frame, "model file frame " + mf.frame + " != task frame " + T::frame);
  require(mf.frame_index < model.frames.size() && model.frames[mf.frame_index].name == T::frame,
          "frame index of " + mf.frame);
  if (T::Def::JointCoord >= 0)
    require(mf.joints[T::Def::JointCoord] == T::joint_coord, "joint coordinate is not " + std::string(T::joint_coord));
}

template <class T>
struct State {
  double q[T::Def::N], qd[T::Def::N];
  typename T::GenRef gref;
  Ref<T::Def::NZ> ref;
};

template <class T>
struct Sampler {
  std::mt19937_64 rng;
  const ModelFile& mf;
  Sampler(unsigned long seed, const ModelFile& m) : rng(seed), mf(m) {}
  double uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }
  bool draw(State<T>& s) {
    for (int k = 0; k < T::Def::N; ++k) {
      s.q[k] = mf.q0[k] + uniform(-0.2, 0.2);
      s.qd[k] = uniform(-1.0, 1.0);
    }
    if (T::references(uniform(0.0, mf.duration), &s.gref) != T::OK) return false;
    from_generated<T::Def::NZ>(s.gref, s.ref);
    return true;
  }
};

[[maybe_unused]] double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

[[maybe_unused]] std::string json_list(const std::vector<double>& v) {
  std::ostringstream os;
  os.precision(6);
  os << "[";
  for (std::size_t i = 0; i < v.size(); ++i) os << (i ? ", " : "") << v[i];
  os << "]";
  return os.str();
}

constexpr int NV = 4;  // 0: generated C, 1: expert, 2: lu, 3: qr
const char* const kNames[NV] = {"c", "expert", "lu", "qr"};

template <class F>
void for_each_law(F&& f) {
  f(std::integral_constant<int, 0>{});
  f(std::integral_constant<int, 1>{});
  f(std::integral_constant<int, 2>{});
  f(std::integral_constant<int, 3>{});
}

template <class F>
void with_law(int k, F&& f) {
  switch (k) {
    case 0: f(std::integral_constant<int, 0>{}); break;
    case 1: f(std::integral_constant<int, 1>{}); break;
    case 2: f(std::integral_constant<int, 2>{}); break;
    default: f(std::integral_constant<int, 3>{}); break;
  }
}

template <class T>
int run_task(const ModelFile& mf, const Options& opt) {
  constexpr int N = T::Def::N;
  constexpr int NZ = T::Def::NZ;
  const pinocchio::Model model = build_model(mf);
  check_model<T>(model, mf);
  typename T::GenParams params;
  T::default_params(&params);
  // the law alone, like the Pinocchio version: no torque saturation in the wrapper
  for (int k = 0; k < N; ++k) params.u_max[k] = 0;
  if (T::set_params(&params) != 0) throw std::runtime_error("set_params refused the gains");
  const Gains<NZ> gains = gains_from_generated<NZ>(params);
  const auto fid = (pinocchio::FrameIndex)mf.frame_index;
  ExpertCtc<typename T::Def> law_ex(model, fid, T::make_task(), gains);
  PinocchioCtc<typename T::Def, Solver::LU> law_lu(model, fid, T::make_task(), gains);
  PinocchioCtc<typename T::Def, Solver::QR> law_qr(model, fid, T::make_task(), gains);
  // law K at state s; returns its status (K a compile-time constant: one loop per law)
  auto call = [&](auto kc, const State<T>& s, double* u) -> int {
    constexpr int K = decltype(kc)::value;
    if constexpr (K == 0) return T::ctc(&params, s.q, s.qd, &s.gref, u);
    else if constexpr (K == 1) return law_ex(s.q, s.qd, s.ref, u);
    else if constexpr (K == 2) return law_lu(s.q, s.qd, s.ref, u);
    else return law_qr(s.q, s.qd, s.ref, u);
  };

  // ---------------------------------------------------------------- 1. equality
  Sampler<T> sampler(opt.seed, mf);
  double err[NV] = {0.0, 0.0, 0.0, 0.0}, max_u = 0.0;
  int checked = 0, status_mismatch = 0, skipped = 0;
  for (int i = 0; i < opt.nstates; ++i) {
    State<T> s;
    if (!sampler.draw(s)) { ++skipped; continue; }
    double u[NV][N];
    int st[NV];
    for_each_law([&](auto kc) { st[kc()] = call(kc, s, u[kc()]); });
    if (st[1] != st[0] || st[2] != st[0] || st[3] != st[0]) { ++status_mismatch; continue; }
    if (st[0] != T::OK) { ++skipped; continue; }
    double nu = 0.0;
    for (int j = 0; j < N; ++j) nu = std::max(nu, std::abs(u[0][j]));
    for (int k = 1; k < NV; ++k) {
      double du = 0.0;
      for (int j = 0; j < N; ++j) du = std::max(du, std::abs(u[0][j] - u[k][j]));
      err[k] = std::max(err[k], du / std::max(1.0, nu));
    }
    max_u = std::max(max_u, nu);
    ++checked;
  }
  const double max_err = std::max({err[1], err[2], err[3]});
  std::printf("%s: %d states checked (%d skipped, %d status mismatches): max |u_c - u_pin| / max(1, |u|) = "
              "%.3g (expert), %.3g (LU), %.3g (QR); max |u| = %.1f\n", T::name, checked, skipped, status_mismatch,
              err[1], err[2], err[3], max_u);

  // 64 precomputed states for the allocation count and the timing
  constexpr int NS = 64;
  std::vector<State<T>> states(NS);
  Sampler<T> tsampler(opt.seed + 1000, mf);
  for (int i = 0; i < NS;) {
    double u[N];
    if (tsampler.draw(states[i]) && call(std::integral_constant<int, 0>{}, states[i], u) == T::OK) ++i;
  }
  double sink = 0.0;
  auto loop = [&](auto kc, int n) {  // n calls of law kc cycling through the states
    double u[N], acc = 0.0;
    for (int i = 0; i < n; ++i) {
      acc += call(kc, states[i & (NS - 1)], u);
      acc += u[0];
    }
    sink += acc;
  };

  // ---------------------------------------------------------------- 2. heap allocations
  double allocs[NV];
  for_each_law([&](auto kc) {
    const long a0 = g_allocs;
    loop(kc, 1000);
    allocs[kc()] = double(g_allocs - a0) / 1000;
  });
  std::printf("%s: heap allocations per call: C %.3g, expert %.3g, LU %.3g, QR %.3g\n", T::name, allocs[0],
              allocs[1], allocs[2], allocs[3]);
  std::ostringstream js;
  js.precision(6);
  js << "{\"task\": \"" << T::name << "\", \"nq\": " << N << ", \"states_checked\": " << checked
     << ", \"skipped\": " << skipped << ", \"status_mismatch\": " << status_mismatch << ", \"max_rel_err\": " << max_err
     << ", \"max_rel_err_expert\": " << err[1] << ", \"max_rel_err_lu\": " << err[2] << ", \"max_rel_err_qr\": " << err[3]
     << ", \"max_abs_u\": " << max_u << ", \"allocs_per_call_c\": " << allocs[0]
     << ", \"allocs_per_call_expert\": " << allocs[1] << ", \"allocs_per_call_lu\": " << allocs[2]
     << ", \"allocs_per_call_qr\": " << allocs[3] << ", \"allocs_per_call_pin\": " << allocs[1] + allocs[2] + allocs[3]
     << ", \"pinocchio\": \"" << PINOCCHIO_VERSION << "\"";

#ifdef HG_BENCH
  // ---------------------------------------------------------------- 3. timing
  using Clock = std::chrono::steady_clock;
  auto timed = [&](auto kc, int n) {
    const auto t0 = Clock::now();
    loop(kc, n);
    const auto t1 = Clock::now();
    return std::chrono::duration<double, std::nano>(t1 - t0).count() / n;
  };
  if (opt.repeats > 0) {
    for_each_law([&](auto kc) { timed(kc, opt.calls / 4); });  // warm-up
    std::vector<double> t[NV];
    for (int r = 0; r < opt.repeats; ++r)  // interleaved blocks; the order rotates
      for (int j = 0; j < NV; ++j)
        with_law((r + j) % NV, [&](auto kc) { t[kc()].push_back(timed(kc, opt.calls)); });
    double ns[NV];
    for (int k = 0; k < NV; ++k) ns[k] = median(t[k]);
    std::printf("%s: ns/call (median of %d x %d calls, interleaved): generated C %.0f, expert %.0f, LU %.0f, QR %.0f;"
                " ratio to C: expert %.2f, LU %.2f, QR %.2f\n", T::name, opt.repeats, opt.calls, ns[0], ns[1], ns[2],
                ns[3], ns[1] / ns[0], ns[2] / ns[0], ns[3] / ns[0]);
    js << ", \"repeats\": " << opt.repeats << ", \"calls\": " << opt.calls;
    for (int k = 0; k < NV; ++k)
      js << ", \"" << kNames[k] << "_ns\": " << ns[k] << ", \"" << kNames[k] << "_ns_all\": " << json_list(t[k]);
  }
  // ---------------------------------------------------------------- 4. instruction counts
  if (opt.callgrind > 0) {
#ifdef HG_HAVE_CALLGRIND
    for_each_law([&](auto kc) {
      loop(kc, NS);  // warm
      CALLGRIND_ZERO_STATS;
      CALLGRIND_TOGGLE_COLLECT;
      loop(kc, opt.callgrind);
      CALLGRIND_TOGGLE_COLLECT;
      CALLGRIND_DUMP_STATS_AT(kNames[kc()]);
    });
    js << ", \"callgrind_calls\": " << opt.callgrind;
#else
    throw std::runtime_error("built without <valgrind/callgrind.h>: no --callgrind");
#endif
  }
#endif
  js << ", \"sink\": " << (sink == sink ? 0 : 1) << "}";
  std::printf("%s\n", js.str().c_str());
  return (checked > 0 && status_mismatch == 0) ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s MODEL_FILE [--states N] [--repeats R] [--calls C] [--seed S] [--callgrind K]\n",
                 argv[0]);
    return 2;
  }
  Options opt;
  for (int i = 2; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    if (k == "--states") opt.nstates = std::atoi(argv[i + 1]);
    else if (k == "--repeats") opt.repeats = std::atoi(argv[i + 1]);
    else if (k == "--calls") opt.calls = std::atoi(argv[i + 1]);
    else if (k == "--seed") opt.seed = std::strtoul(argv[i + 1], nullptr, 10);
    else if (k == "--callgrind") opt.callgrind = std::atoi(argv[i + 1]);
    else { std::fprintf(stderr, "unknown option %s\n", k.c_str()); return 2; }
  }
  try {
    const ModelFile mf = read_model_file(argv[1]);
    if (mf.task == PandaPlane::name) return run_task<PandaPlane>(mf, opt);
    if (mf.task == Ur5Table::name) return run_task<Ur5Table>(mf, opt);
    throw std::runtime_error("task " + mf.task + " is not in this program (tasks.hpp)");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pin_ctc: %s\n", e.what());
    return 1;
  }
}
