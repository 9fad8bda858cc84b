// pinocchio_ctc.hpp -- the computed-torque hybrid law of hybridgen, written by hand with Pinocchio:
// the baseline of issue 14 ("old" in the bench: a second rnea() call and Eigen's generic
// fixed-size solvers).  expert_ctc.hpp is the strongest version (one pass, fixed-size elimination).
//
// Same law as the generated C function <p>_ctc (docs/derivation.md, hybridgen/symbolic/laws/ctc.py):
//
//   F(q)  = n . (p - p0)                      plane constraint on the task frame      (m = 1)
//   s1(q) = [x, y, r02, r12, atan2(r10, r00) (, q_k)]   task coordinates of the frame (n - m)
//   a     = z1d'' - K1 (S1 q' - z1d') - K2 (s1 - z1d)
//   qdd*  = S^-1 [a - S1dot q'; -Jdot q'],    S = [S1; J]   (fixed-size LU or Householder QR)
//   u     = rnea(q, q', qdd*) - J^T lamd
//
// Pinocchio recipe: one forwardKinematics pass with (q, q', 0) gives placements, velocities
// and the drift accelerations; computeJointJacobians reuses its placements; the frame Jacobian
// (LOCAL_WORLD_ALIGNED) gives J and the rows of S1; the frame's classical acceleration at zero
// joint acceleration gives Jdot q' and S1dot q'.  The rotation entries rij = R(i, j) (world
// rotation of the frame) are differentiated as hybridgen's chain rule does:
//   d(R c_j)/dq_k = Jw_k x R c_j,   (R c_j)'' = wd x R c_j + w x (w x R c_j)   at q'' = 0.
//
// Every quantity of the hot path is a fixed-size Eigen object or a member preallocated at
// construction: no heap allocation per call (the benchmark counts them).
#pragma once

#include <pinocchio/fwd.hpp>

#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace hgbench {

enum Status { OK = 0, ERR_NONFINITE = 2, ERR_SINGULAR = 4, ERR_OUTPUT = 6 };

// Solver of S qdd* = rhs.  Both refuse a near-singular S by min |d_ii| / max |d_ii| < rcond_min,
// d the diagonal of R (QR: the measure of hybridgen's qr_solve and <P>_RCOND_MIN) or of U (LU).
enum class Solver { LU, QR };

// The task as hybridgen's task file states it (plane constraint, the five frame coordinates and,
// when JointCoord >= 0, the joint coordinate q[JointCoord]).
template <int N_, int JointCoord_>
struct PlaneTask {
  static constexpr int N = N_;
  static constexpr int NZ = N_ - 1;
  static constexpr int JointCoord = JointCoord_;
  static_assert(NZ == 5 + (JointCoord_ >= 0 ? 1 : 0), "coordinates x y r02 r12 yaw (+ joint)");
  Eigen::Vector3d plane_point, plane_normal;  // normal: unit, pointing to the free side
};

// Desired trajectory at one instant, in this program's own layout (filled from the generated
// struct by tasks.hpp: from_generated, the only place that names generated fields).
template <int NZ>
struct Ref {
  Eigen::Matrix<double, NZ, 1> z1d, z1d_dot, z1d_ddot;
  double lamd;
};

template <int NZ>
struct Gains {
  Eigen::Matrix<double, NZ, 1> K1, K2;  // diagonal gains
};

template <class Task, Solver Sol = Solver::LU>
class PinocchioCtc {
 public:
  static constexpr int N = Task::N;
  static constexpr int NZ = Task::NZ;
  using VecN = Eigen::Matrix<double, N, 1>;
  using VecZ = Eigen::Matrix<double, NZ, 1>;
  using MatN = Eigen::Matrix<double, N, N>;
  using Mat6N = Eigen::Matrix<double, 6, N>;
  using Mat3N = Eigen::Matrix<double, 3, N>;
  using RowN = Eigen::Matrix<double, 1, N>;
  // Pinocchio 4 passes vectors on as Eigen::Ref<const PlainObject>: a Map of VectorXd makes the
  // algorithms one instantiation for every task (the wheel's compiled one in the check build)
  using MapX = Eigen::Map<const Eigen::VectorXd>;

  double rcond_min = 1e-7;  // as <P>_RCOND_MIN of the generated package

  PinocchioCtc(const pinocchio::Model& model, pinocchio::FrameIndex frame, const Task& task,
               const Gains<NZ>& gains)
      : model_(model), data_(model), frame_(frame), task_(task), gains_(gains),
        q_(VecN::Zero()), v_(VecN::Zero()), a0_(VecN::Zero()), qdd_(VecN::Zero()) {
    J6_.setZero();
  }

  // Torques u[N] at the measured state (q, q') for the reference ref; returns a Status.
  int operator()(const double* q, const double* qd, const Ref<NZ>& ref, double* u) {
    using pinocchio::LOCAL_WORLD_ALIGNED;
    q_ = Eigen::Map<const VecN>(q);
    v_ = Eigen::Map<const VecN>(qd);
    if (!q_.allFinite() || !v_.allFinite() || !ref.z1d.allFinite() || !ref.z1d_dot.allFinite() ||
        !ref.z1d_ddot.allFinite() || !std::isfinite(ref.lamd))
      return ERR_NONFINITE;

    // one kinematics pass: placements, velocities, accelerations at q'' = 0 (the drifts)
    pinocchio::forwardKinematics(model_, data_, MapX(q_.data(), N), MapX(v_.data(), N), MapX(a0_.data(), N));
    pinocchio::computeJointJacobians(model_, data_);  // reuses data_.oMi of the pass above
    pinocchio::getFrameJacobian(model_, data_, frame_, LOCAL_WORLD_ALIGNED, J6_);  // sets oMf
    const pinocchio::SE3& M = data_.oMf[frame_];
    const pinocchio::Motion acc =
        pinocchio::getFrameClassicalAcceleration(model_, data_, frame_, LOCAL_WORLD_ALIGNED);

    const Eigen::Matrix3d& R = M.rotation();
    const Eigen::Vector3d& p = M.translation();
    const auto Jv = J6_.template topRows<3>();
    const auto Jw = J6_.template bottomRows<3>();
    const Eigen::Vector3d w = Jw * v_;
    const Eigen::Vector3d pdd = acc.linear();
    const Eigen::Vector3d wd = acc.angular();

    // constraint: F = n . (p - p0), J = n^T Jv, Jdot q' = n . pdd   (last row of S)
    const Eigen::Vector3d& nrm = task_.plane_normal;
    const RowN Jrow = nrm.transpose() * Jv;
    const double Jdot_qd = nrm.dot(pdd);

    // coordinates, their Jacobian S1 (rows of S) and S1dot q'
    VecZ s1, S1dot_qd;
    // x, y
    S_.row(0) = Jv.row(0);
    S_.row(1) = Jv.row(1);
    s1(0) = p(0);
    s1(1) = p(1);
    S1dot_qd(0) = pdd(0);
    S1dot_qd(1) = pdd(1);
    // r02, r12: entries of the column c2 = R e_z
    {
      const Eigen::Vector3d c = R.col(2);
      const Eigen::Vector3d d1 = w.cross(c);
      const Eigen::Vector3d d2 = wd.cross(c) + w.cross(d1);
      const Mat3N G = -skew(c) * Jw;
      S_.row(2) = G.row(0);
      S_.row(3) = G.row(1);
      s1(2) = c(0);
      s1(3) = c(1);
      S1dot_qd(2) = d2(0);
      S1dot_qd(3) = d2(1);
    }
    // yaw = atan2(r10, r00) on the column c0 = R e_x
    {
      const Eigen::Vector3d c = R.col(0);
      const Eigen::Vector3d d1 = w.cross(c);
      const Eigen::Vector3d d2 = wd.cross(c) + w.cross(d1);
      const Mat3N G = -skew(c) * Jw;
      const double x = c(0), y = c(1), r2 = x * x + y * y;
      const double fy = x / r2, fx = -y / r2;
      const double fyy = -2.0 * x * y / (r2 * r2), fxx = -fyy, fxy = (y * y - x * x) / (r2 * r2);
      S_.row(4) = fy * G.row(1) + fx * G.row(0);
      s1(4) = std::atan2(y, x);
      S1dot_qd(4) = fy * d2(1) + fx * d2(0) + fyy * d1(1) * d1(1) + 2.0 * fxy * d1(1) * d1(0) +
                    fxx * d1(0) * d1(0);
    }
    if constexpr (Task::JointCoord >= 0) {  // joint coordinate q_k fixes the redundancy
      S_.row(5).setZero();
      S_(5, Task::JointCoord) = 1.0;
      s1(5) = q_(Task::JointCoord);
      S1dot_qd(5) = 0.0;
    }
    S_.row(NZ) = Jrow;

    // commanded task acceleration and qdd* = S^-1 [a - S1dot q'; -Jdot q']
    const VecZ z1dot = S_.template topRows<NZ>() * v_;
    const VecZ a = ref.z1d_ddot - gains_.K1.cwiseProduct(z1dot - ref.z1d_dot) -
                   gains_.K2.cwiseProduct(s1 - ref.z1d);
    VecN rhs;
    rhs.template head<NZ>() = a - S1dot_qd;
    rhs(NZ) = -Jdot_qd;
    VecN diag;
    if constexpr (Sol == Solver::QR) {
      qr_.compute(S_);
      diag = qr_.matrixQR().diagonal().cwiseAbs();
    } else {
      lu_.compute(S_);
      diag = lu_.matrixLU().diagonal().cwiseAbs();
    }
    const double rcond = diag.minCoeff() / diag.maxCoeff();
    if (!(rcond >= rcond_min)) return ERR_SINGULAR;
    if constexpr (Sol == Solver::QR) qdd_ = qr_.solve(rhs);
    else qdd_ = lu_.solve(rhs);

    // u = D qdd* + c - J^T lamd, one Newton-Euler pass
    const VecN tau = pinocchio::rnea(model_, data_, MapX(q_.data(), N), MapX(v_.data(), N), MapX(qdd_.data(), N)) -
                     Jrow.transpose() * ref.lamd;
    if (!tau.allFinite()) return ERR_OUTPUT;
    Eigen::Map<VecN> out(u);
    out = tau;
    return OK;
  }

 private:
  static Eigen::Matrix3d skew(const Eigen::Vector3d& a) {
    Eigen::Matrix3d s;
    s << 0.0, -a(2), a(1), a(2), 0.0, -a(0), -a(1), a(0), 0.0;
    return s;
  }

  const pinocchio::Model& model_;
  pinocchio::Data data_;
  pinocchio::FrameIndex frame_;
  Task task_;
  Gains<NZ> gains_;
  VecN q_, v_, a0_, qdd_;
  Mat6N J6_;
  MatN S_;
  Eigen::HouseholderQR<MatN> qr_;
  Eigen::PartialPivLU<MatN> lu_;
};

}  // namespace hgbench
