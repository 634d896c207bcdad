// Algorithm 1: the tree's build (light_gathering_tree.h). Packing is in
// packed_tree.cpp, the gathers in tree_gather.cpp.
#include "lgt/light_gathering_tree.h"

#include <algorithm>
#include <cstdlib>
#include <unordered_map>

#include "core/error.h"

namespace lgtsim {

std::vector<int> LightGatheringTree::NodesPerLevel() const {
  std::vector<int> n(plane_count + 1, 0);
  for (uint8_t l : level) ++n[l];
  return n;
}

int LightGatheringTree::MaxOffsetX() const {
  int m = 0;
  for (int16_t v : dx) m = std::max(m, std::abs(int(v)));
  return m;
}
int LightGatheringTree::MaxOffsetY() const {
  int m = 0;
  for (int16_t v : dy) m = std::max(m, std::abs(int(v)));
  return m;
}

LightGatheringTree BuildTree(const Eye& eye, const PupilGrid& grid, const DepthPlanes& planes,
                             double focal_px) {
  ValidateEye(eye);
  return BuildTree(TraceEyeRays(eye, grid.points), planes, focal_px);
}

LightGatheringTree BuildTree(const std::vector<PupilRay>& rays, const DepthPlanes& planes, double focal_px) {
  Require(!rays.empty(), "the tree needs at least one ray");
  Require(focal_px > 0, "focal length must be positive");
  const int np = planes.count();
  // 1. Insert every ray's path, creating or reusing a child per cell (algorithm 1).
  struct Build {
    int dx, dy, parent, level, rays = 0;
    std::vector<int> children = {};
  };
  std::vector<Build> nodes{{0, 0, -1, 0}};
  std::unordered_map<uint64_t, int> child_of;  // (parent, dx, dy) -> node
  auto key = [](int parent, int dx, int dy) {
    return (uint64_t(uint32_t(parent)) << 32) | (uint64_t(uint16_t(dx)) << 16) | uint64_t(uint16_t(dy));
  };
  for (const PupilRay& ray : rays) {
    int p = 0;
    nodes[0].rays++;
    for (int k = 0; k < np; ++k) {
      const CellOffset c = CellAt(ray, planes.diopters(k), focal_px);
      Require(std::abs(c.dx) < 32768 && std::abs(c.dy) < 32768,
              "blur too large: a ray leaves the cell range");
      auto [it, inserted] = child_of.try_emplace(key(p, c.dx, c.dy), int(nodes.size()));
      if (inserted) {
        nodes.push_back({c.dx, c.dy, p, k + 1});
        nodes[p].children.push_back(it->second);
      }
      p = it->second;
      nodes[p].rays++;
    }
  }
  // 2. Flatten in depth-first preorder, children in order of creation.
  LightGatheringTree t;
  t.ray_count = static_cast<int>(rays.size());
  t.plane_count = np;
  const size_t n = nodes.size();
  t.dx.reserve(n);
  t.dy.reserve(n);
  t.parent.reserve(n);
  t.rays.reserve(n);
  t.weight.reserve(n);
  t.level.reserve(n);
  t.subtree_end.assign(n, 0);
  struct Item {
    int build_id, flat_parent;
  };
  std::vector<Item> stack{{0, -1}};
  while (!stack.empty()) {
    const Item it = stack.back();
    stack.pop_back();
    const Build& b = nodes[it.build_id];
    const int id = t.node_count();
    t.dx.push_back(int16_t(b.dx));
    t.dy.push_back(int16_t(b.dy));
    t.parent.push_back(it.flat_parent);
    t.rays.push_back(b.rays);
    t.weight.push_back(float(double(b.rays) / t.ray_count));
    t.level.push_back(uint8_t(b.level));
    for (auto c = b.children.rbegin(); c != b.children.rend(); ++c) stack.push_back({*c, id});
  }
  // Subtree ends: in preorder a subtree is contiguous; children come after
  // their parent, so one backward pass carries each end up to the parent.
  for (int i = 0; i < t.node_count(); ++i) t.subtree_end[i] = i + 1;
  for (int i = t.node_count() - 1; i >= 1; --i) {
    const int p = t.parent[i];
    t.subtree_end[p] = std::max(t.subtree_end[p], t.subtree_end[i]);
  }
  return t;
}

}  // namespace lgtsim
