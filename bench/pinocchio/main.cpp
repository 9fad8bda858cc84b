// main.cpp -- hand-written Pinocchio C++ computed-torque hybrid law against the generated C <p>_ctc.
//
//   pin_ctc_<task> MODEL_FILE [--states N] [--repeats R] [--calls C] [--seed S]
//
// MODEL_FILE is written by bench/pinocchio_baseline.py: the full Pinocchio model of the URDF that
// hybridgen loads (a Pinocchio text archive: the pin wheel ships no urdfdom headers, so the C++
// side cannot parse URDF itself), the joints hybridgen locks and the reference configuration
// (pinocchio::buildReducedModel then gives the identical reduced model), the task frame and its
// index, the joint order, q0 and the task duration (from spec.json).
//
// Two C++ variants of the law are run: the linear solve by fixed-size partial-pivot LU (the
// fastest Eigen solver here: the baseline) and by fixed-size Householder QR (hybridgen's solver).
// 1. equality: at N random states (q0 + uniform +-0.2 rad, q' uniform +-1 rad/s, references
//    <p>_references(t) at random t in [0, duration]) the C++ torques equal the generated C
//    torques: max_i |u_c - u_pin| / max(1, max_i |u_c|) is printed (max over the states);
// 2. timing: the laws over 64 precomputed varied states, in interleaved blocks of C calls each
//    (the order rotates), R repeats; the medians (ns per call) and the ratios are printed;
// 3. heap allocations per call of each law during one extra block.
// The last line of stdout is one JSON object with every figure.
#include "tasks.hpp"

#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/serialization.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <new>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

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
constexpr int N = TaskDef::N;
constexpr int NZ = TaskDef::NZ;
using Clock = std::chrono::steady_clock;

struct ModelFile {
  std::string archive, urdf, frame;
  std::size_t frame_index = 0;
  std::vector<std::string> lock, joints;
  std::vector<double> qref, q0;
  double duration = 0.0;
};

ModelFile read_model_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open model file " + path);
  ModelFile m;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string key;
    if (!(ls >> key)) continue;
    if (key == "archive") {
      std::getline(ls >> std::ws, m.archive);
    } else if (key == "urdf") {
      std::getline(ls >> std::ws, m.urdf);
    } else if (key == "frame") {
      ls >> m.frame >> m.frame_index;
    } else if (key == "lock" || key == "joints") {
      std::string s;
      auto& v = key == "lock" ? m.lock : m.joints;
      while (ls >> s) v.push_back(s);
    } else if (key == "qref" || key == "q0") {
      double x;
      auto& v = key == "qref" ? m.qref : m.q0;
      while (ls >> x) v.push_back(x);
    } else if (key == "duration") {
      ls >> m.duration;
    }
  }
  if (m.archive.empty() || m.frame.empty() || m.joints.empty() || m.q0.empty())
    throw std::runtime_error("model file " + path + " lacks archive, frame, joints or q0");
  return m;
}

void require(bool ok, const std::string& what) {
  if (!ok) throw std::runtime_error(what);
}

// The reduced model exactly as hybridgen builds it (hybridgen/symbolic/robot.py: _reduce):
// the full URDF model, then buildReducedModel with the same locked joints and configuration.
pinocchio::Model build_model(const ModelFile& mf) {
  pinocchio::Model full;
  full.loadFromText(mf.archive);
  if (mf.lock.empty()) return full;
  std::vector<pinocchio::JointIndex> ids;
  for (const auto& name : mf.lock) {
    require(full.existJointName(name), "no joint " + name + " to lock");
    ids.push_back(full.getJointId(name));
  }
  std::sort(ids.begin(), ids.end());
  require((int)mf.qref.size() == full.nq, "qref has the wrong size");
  Eigen::VectorXd qref = Eigen::Map<const Eigen::VectorXd>(mf.qref.data(), (Eigen::Index)mf.qref.size());
  return pinocchio::buildReducedModel(full, ids, qref);
}

void check_model(const pinocchio::Model& model, const ModelFile& mf) {
  require(model.nq == N && model.nv == N, "reduced model has nq, nv != " + std::to_string(N));
  require((int)mf.joints.size() == N && (int)mf.q0.size() == N, "joints / q0 of the model file");
  for (int k = 0; k < N; ++k) {
    const auto jid = (pinocchio::JointIndex)(k + 1);
    require(model.names[jid] == mf.joints[k], "joint order: " + model.names[jid] + " != " + mf.joints[k]);
    require(model.joints[jid].idx_q() == k && model.joints[jid].idx_v() == k && model.joints[jid].nq() == 1,
            "joint " + mf.joints[k] + " is not a one-coordinate joint in hybridgen order");
  }
  require(mf.frame == kFrameName, "model file frame " + mf.frame + " != task frame " + kFrameName);
  require(mf.frame_index < model.frames.size() && model.frames[mf.frame_index].name == kFrameName,
          "frame index of " + mf.frame);
  if (TaskDef::JointCoord >= 0)
    require(mf.joints[TaskDef::JointCoord] == kJointCoordName, "joint coordinate is not " +
            std::string(kJointCoordName));
}

struct State {
  double q[N], qd[N];
  GenRef gref;
  Ref<NZ> ref;
};

struct Sampler {
  std::mt19937_64 rng;
  const ModelFile& mf;
  Sampler(unsigned long seed, const ModelFile& m) : rng(seed), mf(m) {}
  double uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); }
  bool draw(State& s) {
    for (int k = 0; k < N; ++k) {
      s.q[k] = mf.q0[k] + uniform(-0.2, 0.2);
      s.qd[k] = uniform(-1.0, 1.0);
    }
    if (HG(references)(uniform(0.0, mf.duration), &s.gref) != HG_OK) return false;
    from_generated(s.gref, s.ref);
    return true;
  }
};

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string json_list(const std::vector<double>& v) {
  std::ostringstream os;
  os.precision(6);
  os << "[";
  for (std::size_t i = 0; i < v.size(); ++i) os << (i ? ", " : "") << v[i];
  os << "]";
  return os.str();
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: %s MODEL_FILE [--states N] [--repeats R] [--calls C] [--seed S]\n", argv[0]);
    return 2;
  }
  int nstates = 200, repeats = 15, calls = 20000;
  unsigned long seed = 1;
  for (int i = 2; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    if (k == "--states") nstates = std::atoi(argv[i + 1]);
    else if (k == "--repeats") repeats = std::atoi(argv[i + 1]);
    else if (k == "--calls") calls = std::atoi(argv[i + 1]);
    else if (k == "--seed") seed = std::strtoul(argv[i + 1], nullptr, 10);
    else { std::fprintf(stderr, "unknown option %s\n", k.c_str()); return 2; }
  }
  try {
    const ModelFile mf = read_model_file(argv[1]);
    const pinocchio::Model model = build_model(mf);
    check_model(model, mf);
    GenParams params;
    HG(default_params)(&params);
    // the law alone, like the Pinocchio version: no torque saturation in the wrapper
    for (int k = 0; k < N; ++k) params.u_max[k] = 0;
    if (HG(set_params)(&params) != 0) throw std::runtime_error("set_params refused the gains");
    const Gains<NZ> gains = gains_from_generated(params);
    const auto fid = (pinocchio::FrameIndex)mf.frame_index;
    PinocchioCtc<TaskDef, Solver::LU> law_lu(model, fid, make_task(), gains);
    PinocchioCtc<TaskDef, Solver::QR> law_qr(model, fid, make_task(), gains);

    // ---------------------------------------------------------------- 1. equality
    Sampler sampler(seed, mf);
    double err_lu = 0.0, err_qr = 0.0, max_u = 0.0;
    int checked = 0, status_mismatch = 0, skipped = 0;
    auto rel_err = [](const double* uc, const double* up) {
      double du = 0.0, nu = 0.0;
      for (int k = 0; k < N; ++k) {
        du = std::max(du, std::abs(uc[k] - up[k]));
        nu = std::max(nu, std::abs(uc[k]));
      }
      return du / std::max(1.0, nu);
    };
    for (int i = 0; i < nstates; ++i) {
      State s;
      if (!sampler.draw(s)) { ++skipped; continue; }
      double uc[N], ul[N], uq[N];
      const int sc = HG(ctc)(&params, s.q, s.qd, &s.gref, uc);
      const int sl = law_lu(s.q, s.qd, s.ref, ul);
      const int sq = law_qr(s.q, s.qd, s.ref, uq);
      if (sc != sl || sc != sq) { ++status_mismatch; continue; }
      if (sc != HG_OK) { ++skipped; continue; }
      err_lu = std::max(err_lu, rel_err(uc, ul));
      err_qr = std::max(err_qr, rel_err(uc, uq));
      for (int k = 0; k < N; ++k) max_u = std::max(max_u, std::abs(uc[k]));
      ++checked;
    }
    const double max_err = std::max(err_lu, err_qr);
    std::printf("%s: %d states checked (%d skipped, %d status mismatches): max |u_c - u_pin| / max(1, |u|) = "
                "%.3g (LU), %.3g (QR); max |u| = %.1f\n", kTaskName, checked, skipped, status_mismatch, err_lu,
                err_qr, max_u);

    // ---------------------------------------------------------------- 2. timing
    constexpr int NS = 64;
    std::vector<State> states(NS);
    Sampler tsampler(seed + 1000, mf);
    for (int i = 0; i < NS;) {
      double u[N];
      if (tsampler.draw(states[i]) && HG(ctc)(&params, states[i].q, states[i].qd, &states[i].gref, u) == HG_OK) ++i;
    }
    volatile double sink = 0.0;
    // ns per call of f(state, u) over n calls cycling through the 64 states
    auto timed = [&](int n, auto&& f) {
      double u[N], acc = 0.0;
      const auto t0 = Clock::now();
      for (int i = 0; i < n; ++i) {
        const State& s = states[i & (NS - 1)];
        acc += f(s, u);
        acc += u[0];
      }
      const auto t1 = Clock::now();
      sink = sink + acc;
      return std::chrono::duration<double, std::nano>(t1 - t0).count() / n;
    };
    auto f_c = [&](const State& s, double* u) { return HG(ctc)(&params, s.q, s.qd, &s.gref, u); };
    auto f_lu = [&](const State& s, double* u) { return law_lu(s.q, s.qd, s.ref, u); };
    auto f_qr = [&](const State& s, double* u) { return law_qr(s.q, s.qd, s.ref, u); };
    timed(calls / 4, f_c);  // warm-up
    timed(calls / 4, f_lu);
    timed(calls / 4, f_qr);
    std::vector<double> tc, tl, tq;
    for (int r = 0; r < repeats; ++r) {  // interleaved blocks; the order rotates
      for (int j = 0; j < 3; ++j) {
        switch ((r + j) % 3) {
          case 0: tc.push_back(timed(calls, f_c)); break;
          case 1: tl.push_back(timed(calls, f_lu)); break;
          default: tq.push_back(timed(calls, f_qr)); break;
        }
      }
    }
    const double c_ns = median(tc), lu_ns = median(tl), qr_ns = median(tq);
    std::printf("%s: generated C %.0f ns/call, Pinocchio C++ %.0f ns/call (LU; %.0f with QR), ratio %.2f (QR %.2f)"
                " (median of %d x %d calls)\n", kTaskName, c_ns, lu_ns, qr_ns, lu_ns / c_ns, qr_ns / c_ns, repeats,
                calls);

    // ---------------------------------------------------------------- 3. heap allocations
    const int nalloc = 1000;
    long a0 = g_allocs;
    timed(nalloc, f_c);
    const double allocs_c = double(g_allocs - a0) / nalloc;
    a0 = g_allocs;
    timed(nalloc, f_lu);
    timed(nalloc, f_qr);
    const double allocs_pin = double(g_allocs - a0) / (2 * nalloc);
    std::printf("%s: heap allocations per call: C %.3g, Pinocchio C++ %.3g\n", kTaskName, allocs_c, allocs_pin);

    std::printf("{\"task\": \"%s\", \"nq\": %d, \"states_checked\": %d, \"skipped\": %d, \"status_mismatch\": %d, "
                "\"max_rel_err\": %.6g, \"max_rel_err_lu\": %.6g, \"max_rel_err_qr\": %.6g, \"max_abs_u\": %.6g, "
                "\"c_ns\": %.6g, \"pin_ns\": %.6g, \"pin_qr_ns\": %.6g, \"ratio\": %.6g, \"ratio_qr\": %.6g, "
                "\"repeats\": %d, \"calls\": %d, \"c_ns_all\": %s, \"pin_ns_all\": %s, \"pin_qr_ns_all\": %s, "
                "\"allocs_per_call_c\": %.6g, \"allocs_per_call_pin\": %.6g, \"pinocchio\": \"%s\"}\n",
                kTaskName, N, checked, skipped, status_mismatch, max_err, err_lu, err_qr, max_u, c_ns, lu_ns, qr_ns,
                lu_ns / c_ns, qr_ns / c_ns, repeats, calls, json_list(tc).c_str(), json_list(tl).c_str(),
                json_list(tq).c_str(), allocs_c, allocs_pin, PINOCCHIO_VERSION);
    return (checked > 0 && status_mismatch == 0) ? 0 : 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "pin_ctc_%s: %s\n", kTaskName, e.what());
    return 1;
  }
}
