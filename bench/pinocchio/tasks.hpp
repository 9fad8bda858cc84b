// tasks.hpp -- the two benchmarked tasks, by hand, and the glue to their generated C packages.
//
// One program serves both tasks (compile with -I generated/panda_plane -I generated/ur5_table;
// the generated symbols have the task's prefix).  Each task is a traits struct: its definition
// (PlaneTask), its names, and the generated functions it calls (TaskTraits::ctc is <task>_ctc).
//
// The task definitions repeat the task files (hybridgen/tasks/<task>.toml):
//   panda_plane: frame panda_hand_tcp, plane z = 0.4 (normal +z),
//                coordinates x, y, r02, r12, atan2(r10, r00), q[2] (panda_joint3)
//   ur5_table:   frame tool0, plane z = 0.25 (normal +z), coordinates x, y, r02, r12, atan2(r10, r00)
#pragma once

#include "expert_ctc.hpp"
#include "pinocchio_ctc.hpp"

#include "panda_plane.h"
#include "ur5_table.h"

#include <type_traits>
#include <utility>

namespace hgbench {

#define HG_TASK_TRAITS(P, UP)                                                                    \
  using GenRef = P##_ref;                                                                        \
  using GenParams = P##_params;                                                                  \
  static constexpr int OK = UP##_OK;                                                             \
  static constexpr int NQ = UP##_NQ, NZ = UP##_NZ, NLAM = UP##_NLAM;                              \
  static int ctc(const GenParams* p, const double* q, const double* qd, const GenRef* r, double* u) { \
    return P##_ctc(p, q, qd, r, u);                                                              \
  }                                                                                              \
  static int references(double t, GenRef* r) { return P##_references(t, r); }                   \
  static void default_params(GenParams* p) { P##_default_params(p); }                            \
  static int set_params(GenParams* p) { return P##_set_params(p); }

struct PandaPlane {
  HG_TASK_TRAITS(panda_plane, PANDA_PLANE)
  using Def = PlaneTask<7, 2>;
  static constexpr const char* name = "panda_plane";
  static constexpr const char* frame = "panda_hand_tcp";
  static constexpr const char* joint_coord = "panda_joint3";
  static Def make_task() {
    Def t;
    t.plane_point = Eigen::Vector3d(0.0, 0.0, 0.4);
    t.plane_normal = Eigen::Vector3d(0.0, 0.0, 1.0);
    return t;
  }
};

struct Ur5Table {
  HG_TASK_TRAITS(ur5_table, UR5_TABLE)
  using Def = PlaneTask<6, -1>;
  static constexpr const char* name = "ur5_table";
  static constexpr const char* frame = "tool0";
  static constexpr const char* joint_coord = "";
  static Def make_task() {
    Def t;
    t.plane_point = Eigen::Vector3d(0.0, 0.0, 0.25);
    t.plane_normal = Eigen::Vector3d(0.0, 0.0, 1.0);
    return t;
  }
};
#undef HG_TASK_TRAITS

template <class T>
constexpr bool check_traits() {
  static_assert(T::NQ == T::Def::N, "joint count of the generated package");
  static_assert(T::NZ == T::Def::NZ, "coordinate count of the generated package");
  static_assert(T::NLAM == 1, "one plane constraint");
  return true;
}
static_assert(check_traits<PandaPlane>() && check_traits<Ur5Table>());

// ---------------------------------------------------------------------------------------------
// The ONLY code that names fields of the generated structs (<p>_ref and <p>_params).
// The generated API renames z1d_d -> z1d_dot and z1d_dd -> z1d_ddot (issue 14); both spellings
// compile: the branch is chosen by whether <p>_ref has a member z1d_dot.
template <class R, class = void>
struct has_dot_names : std::false_type {};
template <class R>
struct has_dot_names<R, std::void_t<decltype(std::declval<const R&>().z1d_dot)>> : std::true_type {};

template <int NZ, class R>
inline void from_generated(const R& g, Ref<NZ>& r) {
  r.z1d = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(g.z1d);
  if constexpr (has_dot_names<R>::value) {
    r.z1d_dot = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(g.z1d_dot);
    r.z1d_ddot = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(g.z1d_ddot);
  } else {
    r.z1d_dot = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(g.z1d_d);
    r.z1d_ddot = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(g.z1d_dd);
  }
  r.lamd = g.lamd[0];
}

template <int NZ, class P>
inline Gains<NZ> gains_from_generated(const P& p) {
  Gains<NZ> g;
  g.K1 = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(p.K1);
  g.K2 = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(p.K2);
  return g;
}
// ---------------------------------------------------------------------------------------------

}  // namespace hgbench
