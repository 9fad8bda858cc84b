// tasks.hpp -- the two benchmarked tasks, by hand, and the glue to their generated C packages.
//
// Compile with exactly one of -DHG_TASK_PANDA_PLANE or -DHG_TASK_UR5_TABLE and with
// -I generated/<task>.  HG(name) pastes the generated prefix: HG(ctc) is <task>_ctc.
//
// The task definitions repeat the task files (hybridgen/tasks/<task>.toml):
//   panda_plane: frame panda_hand_tcp, plane z = 0.4 (normal +z),
//                coordinates x, y, r02, r12, atan2(r10, r00), q[2] (panda_joint3)
//   ur5_table:   frame tool0, plane z = 0.25 (normal +z), coordinates x, y, r02, r12, atan2(r10, r00)
#pragma once

#include "pinocchio_ctc.hpp"

#include <type_traits>
#include <utility>

#if defined(HG_TASK_PANDA_PLANE)
#include "panda_plane.h"
#define HG(name) panda_plane_##name
#define HG_NQ PANDA_PLANE_NQ
#define HG_NZ PANDA_PLANE_NZ
#define HG_NLAM PANDA_PLANE_NLAM
#define HG_OK PANDA_PLANE_OK
namespace hgbench {
using TaskDef = PlaneTask<7, 2>;
inline constexpr const char* kTaskName = "panda_plane";
inline constexpr const char* kFrameName = "panda_hand_tcp";
inline constexpr const char* kJointCoordName = "panda_joint3";
inline TaskDef make_task() {
  TaskDef t;
  t.plane_point = Eigen::Vector3d(0.0, 0.0, 0.4);
  t.plane_normal = Eigen::Vector3d(0.0, 0.0, 1.0);
  return t;
}
}  // namespace hgbench
#elif defined(HG_TASK_UR5_TABLE)
#include "ur5_table.h"
#define HG(name) ur5_table_##name
#define HG_NQ UR5_TABLE_NQ
#define HG_NZ UR5_TABLE_NZ
#define HG_NLAM UR5_TABLE_NLAM
#define HG_OK UR5_TABLE_OK
namespace hgbench {
using TaskDef = PlaneTask<6, -1>;
inline constexpr const char* kTaskName = "ur5_table";
inline constexpr const char* kFrameName = "tool0";
inline constexpr const char* kJointCoordName = "";
inline TaskDef make_task() {
  TaskDef t;
  t.plane_point = Eigen::Vector3d(0.0, 0.0, 0.25);
  t.plane_normal = Eigen::Vector3d(0.0, 0.0, 1.0);
  return t;
}
}  // namespace hgbench
#else
#error "define HG_TASK_PANDA_PLANE or HG_TASK_UR5_TABLE"
#endif

static_assert(HG_NQ == hgbench::TaskDef::N, "joint count of the generated package");
static_assert(HG_NZ == hgbench::TaskDef::NZ, "coordinate count of the generated package");
static_assert(HG_NLAM == 1, "one plane constraint");

namespace hgbench {

using GenRef = HG(ref);
using GenParams = HG(params);

// ---------------------------------------------------------------------------------------------
// The ONLY code that names fields of the generated structs (<p>_ref and <p>_params).
// The generated API renames z1d_d -> z1d_dot and z1d_dd -> z1d_ddot (issue 14); both spellings
// compile: the branch is chosen by whether <p>_ref has a member z1d_dot.
template <class R, class = void>
struct has_dot_names : std::false_type {};
template <class R>
struct has_dot_names<R, std::void_t<decltype(std::declval<const R&>().z1d_dot)>> : std::true_type {};

template <class R>
inline void from_generated(const R& g, Ref<TaskDef::NZ>& r) {
  constexpr int NZ = TaskDef::NZ;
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

inline Gains<TaskDef::NZ> gains_from_generated(const GenParams& p) {
  constexpr int NZ = TaskDef::NZ;
  Gains<NZ> g;
  g.K1 = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(p.K1);
  g.K2 = Eigen::Map<const Eigen::Matrix<double, NZ, 1>>(p.K2);
  return g;
}
// ---------------------------------------------------------------------------------------------

}  // namespace hgbench
