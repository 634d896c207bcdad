#include "lgt/light_gathering_tree.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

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
    std::vector<int> children;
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
      Require(std::abs(c.dx) < 32768 && std::abs(c.dy) < 32768, "blur too large: a ray leaves the cell range");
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
  t.dx.reserve(n); t.dy.reserve(n); t.parent.reserve(n); t.rays.reserve(n);
  t.weight.reserve(n); t.level.reserve(n); t.subtree_end.assign(n, 0);
  struct Item { int build_id, flat_parent; };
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

namespace {

cv::Rect ResolveWindow(cv::Rect window, const cv::Mat& color, const cv::Mat& plane_index) {
  Require(color.type() == CV_32FC3 && plane_index.type() == CV_8UC1, "gather needs float RGB and a plane map");
  Require(color.size() == plane_index.size(), "colour and plane map differ in size");
  const cv::Rect full(0, 0, color.cols, color.rows);
  if (window.empty()) return full;
  Require((window & full) == window, "the crop window lies outside the image");
  return window;
}

}  // namespace

cv::Mat Gather(const LightGatheringTree& tree, const cv::Mat& color_in, const cv::Mat& planes_in,
               cv::Rect window) {
  window = ResolveWindow(window, color_in, planes_in);
  const cv::Mat color = color_in.isContinuous() ? color_in : color_in.clone();
  const cv::Mat planes = planes_in.isContinuous() ? planes_in : planes_in.clone();
  const int W = color.cols, H = color.rows, N = tree.node_count();
  // Packed per-node records: linear offsets for the interior, 2-D for the border.
  struct Node {
    int32_t off, parent_off;  // linear pixel offsets of the node and its parent
    float weight;
    int32_t end;              // subtree end
    int16_t dx, dy, pdx, pdy;
    int32_t plane;
  };
  std::vector<Node> nodes(N);
  for (int i = 1; i < N; ++i) {
    const int p = tree.parent[i];
    nodes[i] = {tree.dy[i] * W + tree.dx[i], tree.dy[p] * W + tree.dx[p], tree.weight[i],
                tree.subtree_end[i], tree.dx[i], tree.dy[i], tree.dx[p], tree.dy[p], tree.level[i] - 1};
  }
  const int mx = tree.MaxOffsetX(), my = tree.MaxOffsetY();
  const float* I = color.ptr<float>();
  const uint8_t* P = planes.ptr<uint8_t>();
  cv::Mat out(window.size(), CV_32FC3);

  tbb::parallel_for(tbb::blocked_range<int>(0, window.height), [&](const tbb::blocked_range<int>& rows) {
    for (int oy = rows.begin(); oy != rows.end(); ++oy) {
      const int cy = window.y + oy;
      float* o = out.ptr<float>(oy);
      for (int ox = 0; ox < window.width; ++ox) {
        const int cx = window.x + ox;
        float r = 0, g = 0, b = 0;
        const bool interior = cx >= mx && cx < W - mx && cy >= my && cy < H - my;
        if (interior) {
          const int c = cy * W + cx;
          const uint8_t* Pc = P + c;
          const float* Ic = I + 3 * c;
          for (int i = 1; i < N;) {
            const Node& n = nodes[i];
            const int pq = Pc[n.off];
            if (pq > n.plane) { ++i; continue; }                 // the ray goes on
            const int src = 3 * (pq == n.plane ? n.off : n.parent_off);  // hit : disocclusion
            r += n.weight * Ic[src];
            g += n.weight * Ic[src + 1];
            b += n.weight * Ic[src + 2];
            i = n.end;
          }
        } else {
          auto at = [&](int dx, int dy) {
            return std::clamp(cy + dy, 0, H - 1) * W + std::clamp(cx + dx, 0, W - 1);
          };
          for (int i = 1; i < N;) {
            const Node& n = nodes[i];
            const int q = at(n.dx, n.dy);
            const int pq = P[q];
            if (pq > n.plane) { ++i; continue; }
            const int src = 3 * (pq == n.plane ? q : at(n.pdx, n.pdy));
            r += n.weight * I[src];
            g += n.weight * I[src + 1];
            b += n.weight * I[src + 2];
            i = n.end;
          }
        }
        o[3 * ox] = r;
        o[3 * ox + 1] = g;
        o[3 * ox + 2] = b;
      }
    }
  });
  return out;
}

namespace {

struct RecursiveGather {
  const LightGatheringTree& t;
  const cv::Mat& color;
  const cv::Mat& planes;
  const std::vector<std::vector<int>>& children;
  int cx = 0, cy = 0;

  cv::Vec3f Color(int dx, int dy) const {
    return color.at<cv::Vec3f>(std::clamp(cy + dy, 0, color.rows - 1), std::clamp(cx + dx, 0, color.cols - 1));
  }
  int Plane(int dx, int dy) const {
    return planes.at<uchar>(std::clamp(cy + dy, 0, planes.rows - 1), std::clamp(cx + dx, 0, planes.cols - 1));
  }
  // GatherLight(nd, npi) of algorithm 2; the root has no plane.
  cv::Vec3f GatherLight(int nd) const {
    if (nd != 0) {
      const int npi = t.level[nd] - 1;
      const int ipi = Plane(t.dx[nd], t.dy[nd]);
      if (ipi < npi) {
        const int p = t.parent[nd];
        return t.weight[nd] * Color(t.dx[p], t.dy[p]);
      }
      if (ipi == npi) return t.weight[nd] * Color(t.dx[nd], t.dy[nd]);
    }
    cv::Vec3f sum(0, 0, 0);
    for (int c : children[nd]) sum += GatherLight(c);
    return sum;
  }
};

}  // namespace

cv::Mat GatherRecursive(const LightGatheringTree& tree, const cv::Mat& color, const cv::Mat& planes,
                        cv::Rect window) {
  window = ResolveWindow(window, color, planes);
  std::vector<std::vector<int>> children(tree.node_count());
  for (int i = 1; i < tree.node_count(); ++i) children[tree.parent[i]].push_back(i);
  const RecursiveGather g{tree, color, planes, children};
  cv::Mat out(window.size(), CV_32FC3);
  tbb::parallel_for(tbb::blocked_range<int>(0, window.height), [&](const tbb::blocked_range<int>& rows) {
    RecursiveGather local = g;
    for (int oy = rows.begin(); oy != rows.end(); ++oy)
      for (int ox = 0; ox < window.width; ++ox) {
        local.cx = window.x + ox;
        local.cy = window.y + oy;
        out.at<cv::Vec3f>(oy, ox) = local.GatherLight(0);
      }
  });
  return out;
}

}  // namespace lgtsim
