// model_io.cpp -- see model_io.hpp.
#include "model_io.hpp"

#include <pinocchio/algorithm/model.hpp>
#include <pinocchio/serialization.hpp>

#include <algorithm>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace hgbench {

ModelFile read_model_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error("cannot open model file " + path);
  ModelFile m;
  std::string line;
  while (std::getline(in, line)) {
    std::istringstream ls(line);
    std::string key;
    if (!(ls >> key)) continue;
    if (key == "task") {
      ls >> m.task;
    } else if (key == "archive") {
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
  if (m.task.empty() || m.archive.empty() || m.frame.empty() || m.joints.empty() || m.q0.empty())
    throw std::runtime_error("model file " + path + " lacks task, archive, frame, joints or q0");
  return m;
}

pinocchio::Model build_model(const ModelFile& mf) {
  pinocchio::Model full;
  full.loadFromText(mf.archive);
  if (mf.lock.empty()) return full;
  std::vector<pinocchio::JointIndex> ids;
  for (const auto& name : mf.lock) {
    if (!full.existJointName(name)) throw std::runtime_error("no joint " + name + " to lock");
    ids.push_back(full.getJointId(name));
  }
  std::sort(ids.begin(), ids.end());
  if ((int)mf.qref.size() != full.nq) throw std::runtime_error("qref has the wrong size");
  Eigen::VectorXd qref = Eigen::Map<const Eigen::VectorXd>(mf.qref.data(), (Eigen::Index)mf.qref.size());
  return pinocchio::buildReducedModel(full, ids, qref);
}

}  // namespace hgbench
