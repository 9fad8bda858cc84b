// model_io.hpp -- the model file written by bench/pinocchio_baseline.py and hybridgen's reduced model.
//
// Compiled once in its own translation unit (model_io.cpp): the boost serialization of
// pinocchio::Model and buildReducedModel are the costliest templates of the baseline to compile,
// and they do not depend on the task, the law or the optimisation level of the timed code.
#pragma once

#include <pinocchio/fwd.hpp>

#include <pinocchio/multibody.hpp>

#include <cstddef>
#include <string>
#include <vector>

namespace hgbench {

// MODEL_FILE: the full Pinocchio model of the URDF that hybridgen loads (a Pinocchio text
// archive: the pin wheel ships no urdfdom headers, so the C++ side cannot parse URDF itself),
// the joints hybridgen locks and the reference configuration (pinocchio::buildReducedModel then
// gives the identical reduced model), the task and its frame and index, the joint order, q0 and
// the task duration (from spec.json).
struct ModelFile {
  std::string task, archive, urdf, frame;
  std::size_t frame_index = 0;
  std::vector<std::string> lock, joints;
  std::vector<double> qref, q0;
  double duration = 0.0;
};

ModelFile read_model_file(const std::string& path);

// The reduced model exactly as hybridgen builds it (hybridgen/symbolic/robot.py: _reduce):
// the full URDF model, then buildReducedModel with the same locked joints and configuration.
pinocchio::Model build_model(const ModelFile& mf);

}  // namespace hgbench
