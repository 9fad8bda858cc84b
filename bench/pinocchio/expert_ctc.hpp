// expert_ctc.hpp -- the computed-torque hybrid law with Pinocchio, as an expert would write it.
//
// Same law and same inputs as PinocchioCtc (pinocchio_ctc.hpp, which documents the law); two
// changes make it the strongest baseline (issue 25, "an honest speed ratio"):
//
// 1. One kinematics pass.  forwardKinematics(q, q', 0) computes every joint's placement
//    (liMi, oMi), velocity v_i and drift acceleration a_i (its acceleration at q'' = 0).  The
//    frame Jacobian (computeJointJacobians(model, data): no joint evaluated again) and the
//    frame's classical acceleration come from that pass, and so does the RNEA: the joint
//    accelerations are linear in q'', so  a_i(q''*) = a_i(0) + b_i  with
//        b_0 = -g,   b_i = liMi^-1 b_parent(i) + S_i q''*_i,
//    and the RNEA's forces  f_i = I_i (a_i + b_i) + v_i x* (I_i v_i)  and backward sweep
//    tau_i = S_i^T f_i,  f_parent += liMi f_i  follow.  This replaces the second rnea() call,
//    which evaluated every joint (sin, cos), its placement and its velocity again.  The two
//    sweeps are Pinocchio joint visitors, like Pinocchio's own RneaForwardStep and
//    RneaBackwardStep (typed motion subspace S_i, no dynamic-size product).
// 2. A fixed-size elimination for S q''* = rhs: Gaussian elimination with partial pivoting,
//    templated on n, fully unrolled, the right-hand side eliminated with S, the reciprocals
//    of the pivots formed once.  It refuses S by the measure of the LU variant, min |u_ii| /
//    max |u_ii| < rcond_min (u_ii the pivots), so it accepts and refuses the same states.
//
// The task coordinates' rows of S are written from the frame Jacobian directly (the two rows
// of the cross product that are used, not the 3 x n product with a skew matrix).
//
// Pinocchio is given Eigen::Map<const VectorXd> of the fixed-size vectors: Pinocchio 4 passes
// every vector on as Eigen::Ref<const PlainObject>, so the algorithms are one instantiation for
// both tasks (and, with PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION, the wheel's compiled ones).
#pragma once

#include "pinocchio_ctc.hpp"

#include <pinocchio/multibody/visitor.hpp>

#include <utility>

namespace hgbench {

// Gaussian elimination with partial pivoting of A x = b, A n x n (row-major, overwritten),
// b overwritten.  Returns false (x untouched) when min |u_ii| / max |u_ii| < rcond_min or a
// pivot is zero / not finite.
template <int N>
inline bool ge_solve(double (&A)[N][N], double (&b)[N], double (&x)[N], double rcond_min) {
  double inv[N];
  double pmin = 0.0, pmax = 0.0;
#pragma GCC unroll 16
  for (int k = 0; k < N; ++k) {
    int p = k;
    double best = std::abs(A[k][k]);
#pragma GCC unroll 16
    for (int i = k + 1; i < N; ++i) {
      const double c = std::abs(A[i][k]);
      if (c > best) { best = c; p = i; }
    }
    if (p != k) {
#pragma GCC unroll 16
      for (int j = k; j < N; ++j) std::swap(A[k][j], A[p][j]);
      std::swap(b[k], b[p]);
    }
    if (k == 0) pmin = pmax = best;
    else { pmin = std::min(pmin, best); pmax = std::max(pmax, best); }
    inv[k] = 1.0 / A[k][k];
#pragma GCC unroll 16
    for (int i = k + 1; i < N; ++i) {
      const double f = A[i][k] * inv[k];
#pragma GCC unroll 16
      for (int j = k + 1; j < N; ++j) A[i][j] -= f * A[k][j];
      b[i] -= f * b[k];
    }
  }
  if (!(pmin >= rcond_min * pmax) || !(pmax > 0.0)) return false;
#pragma GCC unroll 16
  for (int i = N - 1; i >= 0; --i) {
    double s = b[i];
#pragma GCC unroll 16
    for (int j = i + 1; j < N; ++j) s -= A[i][j] * x[j];
    x[i] = s * inv[i];
  }
  return true;
}

// The RNEA on top of a forwardKinematics(q, q', 0) pass, forward sweep: data.a_gf[i] holds b_i
// (data.a_gf[0] = -g), data.f[i] the body force.
template <class QddType>
struct ReusedRneaForward
    : pinocchio::fusion::JointUnaryVisitorBase<ReusedRneaForward<QddType>> {
  using Model = pinocchio::Model;
  using Data = pinocchio::Data;
  typedef boost::fusion::vector<const Model&, Data&, const QddType&> ArgsType;

  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata,
                   const Model& model, Data& data, const Eigen::MatrixBase<QddType>& qdd) {
    const pinocchio::JointIndex i = jmodel.id();
    const pinocchio::JointIndex parent = model.parents[i];
    data.a_gf[i] = data.liMi[i].actInv(data.a_gf[parent]);
    data.a_gf[i] += jdata.S() * jmodel.JointMappedVelocitySelector(qdd);
    const pinocchio::Motion a = data.a[i] + data.a_gf[i];
    model.inertias[i].__mult__(data.v[i], data.h[i]);
    model.inertias[i].__mult__(a, data.f[i]);
    data.f[i] += data.v[i].cross(data.h[i]);
  }
};

// Backward sweep: tau_i = S_i^T f_i, f_parent += liMi f_i (Pinocchio's RneaBackwardStep).
template <class TauType>
struct ReusedRneaBackward
    : pinocchio::fusion::JointUnaryVisitorBase<ReusedRneaBackward<TauType>> {
  using Model = pinocchio::Model;
  using Data = pinocchio::Data;
  typedef boost::fusion::vector<const Model&, Data&, TauType&> ArgsType;

  template <typename JointModel>
  static void algo(const pinocchio::JointModelBase<JointModel>& jmodel,
                   pinocchio::JointDataBase<typename JointModel::JointDataDerived>& jdata,
                   const Model& model, Data& data, TauType& tau) {
    const pinocchio::JointIndex i = jmodel.id();
    const pinocchio::JointIndex parent = model.parents[i];
    jmodel.JointMappedVelocitySelector(tau) += jdata.S().transpose() * data.f[i];
    if (parent > 0) data.f[parent] += data.liMi[i].act(data.f[i]);
  }
};

template <class Task>
class ExpertCtc {
 public:
  static constexpr int N = Task::N;
  static constexpr int NZ = Task::NZ;
  using VecN = Eigen::Matrix<double, N, 1>;
  using VecZ = Eigen::Matrix<double, NZ, 1>;
  using Mat6N = Eigen::Matrix<double, 6, N>;
  using RowN = Eigen::Matrix<double, 1, N>;
  using MapX = Eigen::Map<const Eigen::VectorXd>;

  double rcond_min = 1e-7;  // as <P>_RCOND_MIN of the generated package

  ExpertCtc(const pinocchio::Model& model, pinocchio::FrameIndex frame, const Task& task, const Gains<NZ>& gains)
      : model_(model), data_(model), frame_(frame), task_(task), gains_(gains),
        a0_(VecN::Zero()), qdd_(VecN::Zero()), tau_(VecN::Zero()) {
    J6_.setZero();
    for (pinocchio::JointIndex i = 1; i < (pinocchio::JointIndex)model.njoints; ++i)
      if (model.joints[i].nv() != 1 || model.joints[i].nq() != 1)
        throw std::runtime_error("ExpertCtc: a joint is not a one-coordinate joint");
  }

  int operator()(const double* q, const double* qd, const Ref<NZ>& ref, double* u) {
    using pinocchio::LOCAL_WORLD_ALIGNED;
    const Eigen::Map<const VecN> qv(q), vv(qd);
    if (!qv.allFinite() || !vv.allFinite() || !ref.z1d.allFinite() || !ref.z1d_dot.allFinite() ||
        !ref.z1d_ddot.allFinite() || !std::isfinite(ref.lamd))
      return ERR_NONFINITE;

    // the one kinematics pass, and what reuses it
    pinocchio::forwardKinematics(model_, data_, MapX(q, N), MapX(qd, N), MapX(a0_.data(), N));
    pinocchio::computeJointJacobians(model_, data_);
    pinocchio::getFrameJacobian(model_, data_, frame_, LOCAL_WORLD_ALIGNED, J6_);  // sets oMf
    const pinocchio::Motion acc =
        pinocchio::getFrameClassicalAcceleration(model_, data_, frame_, LOCAL_WORLD_ALIGNED);
    const pinocchio::SE3& M = data_.oMf[frame_];
    const Eigen::Matrix3d& R = M.rotation();
    const Eigen::Vector3d& p = M.translation();
    const Eigen::Vector3d w = J6_.template bottomRows<3>() * vv;
    const Eigen::Vector3d pdd = acc.linear();
    const Eigen::Vector3d wd = acc.angular();

    // S (rows: x, y, r02, r12, yaw (, q_k), constraint) and the right-hand side
    double S[N][N], rhs[N], x[N];
    VecZ s1, z1dot, S1dot_qd;
    for (int k = 0; k < N; ++k) {
      S[0][k] = J6_(0, k);
      S[1][k] = J6_(1, k);
    }
    s1(0) = p(0);
    s1(1) = p(1);
    S1dot_qd(0) = pdd(0);
    S1dot_qd(1) = pdd(1);
    // d(R c)/dq_k = w_k x c: rows x, y of the cross product (c2 = R e_z for r02, r12; c0 for yaw)
    const Eigen::Vector3d c2 = R.col(2), c0 = R.col(0);
    const Eigen::Vector3d d1_2 = w.cross(c2), d2_2 = wd.cross(c2) + w.cross(d1_2);
    const Eigen::Vector3d d1_0 = w.cross(c0), d2_0 = wd.cross(c0) + w.cross(d1_0);
    const double x0 = c0(0), y0 = c0(1), r2 = x0 * x0 + y0 * y0;
    const double fy = x0 / r2, fx = -y0 / r2;
    const double fyy = -2.0 * x0 * y0 / (r2 * r2), fxx = -fyy, fxy = (y0 * y0 - x0 * x0) / (r2 * r2);
    for (int k = 0; k < N; ++k) {
      const double wx = J6_(3, k), wy = J6_(4, k), wz = J6_(5, k);
      S[2][k] = wy * c2(2) - wz * c2(1);
      S[3][k] = wz * c2(0) - wx * c2(2);
      S[4][k] = fy * (wz * c0(0) - wx * c0(2)) + fx * (wy * c0(2) - wz * c0(1));
    }
    s1(2) = c2(0);
    s1(3) = c2(1);
    S1dot_qd(2) = d2_2(0);
    S1dot_qd(3) = d2_2(1);
    s1(4) = std::atan2(y0, x0);
    S1dot_qd(4) = fy * d2_0(1) + fx * d2_0(0) + fyy * d1_0(1) * d1_0(1) + 2.0 * fxy * d1_0(1) * d1_0(0) +
                  fxx * d1_0(0) * d1_0(0);
    if constexpr (Task::JointCoord >= 0) {
      for (int k = 0; k < N; ++k) S[5][k] = 0.0;
      S[5][Task::JointCoord] = 1.0;
      s1(5) = qv(Task::JointCoord);
      S1dot_qd(5) = 0.0;
    }
    // constraint row J = n^T Jv, Jdot q' = n . pdd
    const Eigen::Vector3d& nrm = task_.plane_normal;
    RowN Jrow;
    for (int k = 0; k < N; ++k) {
      Jrow(k) = nrm(0) * J6_(0, k) + nrm(1) * J6_(1, k) + nrm(2) * J6_(2, k);
      S[NZ][k] = Jrow(k);
    }
    for (int r = 0; r < NZ; ++r) {
      double z = 0.0;
      for (int k = 0; k < N; ++k) z += S[r][k] * qd[k];
      z1dot(r) = z;
    }
    const VecZ a = ref.z1d_ddot - gains_.K1.cwiseProduct(z1dot - ref.z1d_dot) - gains_.K2.cwiseProduct(s1 - ref.z1d);
    for (int r = 0; r < NZ; ++r) rhs[r] = a(r) - S1dot_qd(r);
    rhs[NZ] = -nrm.dot(pdd);
    if (!ge_solve<N>(S, rhs, x, rcond_min)) return ERR_SINGULAR;
    qdd_ = Eigen::Map<const VecN>(x);

    // the RNEA on the kinematics pass: u = rnea(q, q', qdd*) - J^T lamd
    data_.a_gf[0] = -model_.gravity;
    using Fwd = ReusedRneaForward<MapX>;
    const MapX qdd(qdd_.data(), N);
    typename Fwd::ArgsType fargs(model_, data_, qdd);
    for (pinocchio::JointIndex i = 1; i < (pinocchio::JointIndex)model_.njoints; ++i)
      Fwd::run(model_.joints[i], data_.joints[i], fargs);
    tau_.setZero();
    using Bwd = ReusedRneaBackward<Eigen::Map<Eigen::VectorXd>>;
    Eigen::Map<Eigen::VectorXd> tau(tau_.data(), N);
    typename Bwd::ArgsType bargs(model_, data_, tau);
    for (pinocchio::JointIndex i = (pinocchio::JointIndex)model_.njoints - 1; i > 0; --i)
      Bwd::run(model_.joints[i], data_.joints[i], bargs);
    tau_ += model_.armature.cwiseProduct(qdd_) - Jrow.transpose() * ref.lamd;
    if (!tau_.allFinite()) return ERR_OUTPUT;
    Eigen::Map<VecN> out(u);
    out = tau_;
    return OK;
  }

 private:
  const pinocchio::Model& model_;
  pinocchio::Data data_;
  pinocchio::FrameIndex frame_;
  Task task_;
  Gains<NZ> gains_;
  VecN a0_, qdd_, tau_;
  Mat6N J6_;
};

}  // namespace hgbench
