#include "lgt/light_gathering_tree.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstring>
#include <immintrin.h>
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

cv::Rect ResolveWindow(cv::Rect window, const LightGatheringTree& tree, const cv::Mat& color,
                       const PlaneStack& stack) {
  Require(color.type() == CV_32FC3, "gather needs float RGB");
  RequireStackOfSize(stack, color.size(), "the tree's gather");
  Require(tree.plane_count == stack.count(), "the tree was built for " + std::to_string(tree.plane_count) +
                                                 " planes, the plane stack has " + std::to_string(stack.count()));
  const cv::Rect full(0, 0, color.cols, color.rows);
  if (window.empty()) return full;
  Require((window & full) == window, "the crop window lies outside the image");
  return window;
}

}  // namespace

namespace {

// Packed per-node record for the gather: linear offsets for the interior,
// 2-D offsets for the clamped border.
// The gather walks a compressed copy of the tree. A chain of nodes on
// consecutive planes k1..k2 through the same cell, each the only child of the
// one before, is one run: the ray goes on past it iff P > k2, is hit on plane
// P iff k1 <= P <= k2 (it passed k1..P-1, where P > k), and is disoccluded iff
// P < k1 (as at the run's first plane). So a run is one test instead of
// k2 - k1 + 1, with the same terms in the same order as the paper's tree. At
// S = 3 D on Motorcycle the rays' cells move by ~0.04 px per plane, so most
// chains are one or two runs long.
struct GatherNode {
  int32_t off, parent_off;  // linear pixel offsets of the run's cell and of its parent's
  float weight;
  int32_t end;              // one past the run's last descendant (preorder)
  int16_t dx, dy, pdx, pdy;
  int16_t first_plane, last_plane;  // k1, k2
  int16_t depth;                    // runs above it on its path (0 for the root's children)
};

struct PackedTree {
  std::vector<GatherNode> nodes;              // node 0 unused (the root)
  std::vector<std::vector<int32_t>> by_plane;  // runs whose [k1, k2] holds plane k, preorder
  int max_depth = 0;
};

PackedTree PackNodes(const LightGatheringTree& t, int width) {
  PackedTree out;
  std::vector<GatherNode>& runs = out.nodes;
  runs.resize(1);
  std::vector<int> children(t.node_count(), 0), run_of(t.node_count(), 0);
  for (int i = 1; i < t.node_count(); ++i) children[t.parent[i]]++;
  std::vector<int> run_parent(1, -1);
  for (int i = 1; i < t.node_count(); ++i) {  // preorder: parents before children
    const int p = t.parent[i], k = t.level[i] - 1;
    if (p != 0 && children[p] == 1 && t.dx[p] == t.dx[i] && t.dy[p] == t.dy[i]) {
      run_of[i] = run_of[p];
      runs[run_of[i]].last_plane = static_cast<int16_t>(k);
      continue;
    }
    run_of[i] = static_cast<int>(runs.size());
    const int16_t depth = p == 0 ? 0 : static_cast<int16_t>(runs[run_of[p]].depth + 1);
    runs.push_back({t.dy[i] * width + t.dx[i], t.dy[p] * width + t.dx[p], t.weight[i], 0, t.dx[i], t.dy[i],
                    t.dx[p], t.dy[p], static_cast<int16_t>(k), static_cast<int16_t>(k), depth});
    run_parent.push_back(run_of[p]);
    out.max_depth = std::max<int>(out.max_depth, depth);
  }
  const int n = static_cast<int>(runs.size());
  for (int r = 0; r < n; ++r) runs[r].end = r + 1;
  for (int r = n - 1; r >= 1; --r) runs[run_parent[r]].end = std::max(runs[run_parent[r]].end, runs[r].end);
  out.by_plane.resize(t.plane_count);
  for (int r = 1; r < n; ++r)
    for (int k = runs[r].first_plane; k <= runs[r].last_plane; ++k) out.by_plane[k].push_back(r);
  return out;
}

// One pixel, cells clamped to the border: the straightforward flat walk.
inline void GatherPixelClamped(const std::vector<GatherNode>& nodes, const float* I, const uint8_t* P, int W,
                               int H, int cx, int cy, float* out) {
  auto at = [&](int dx, int dy) { return std::clamp(cy + dy, 0, H - 1) * W + std::clamp(cx + dx, 0, W - 1); };
  float r = 0, g = 0, b = 0;
  const int n = static_cast<int>(nodes.size());
  for (int i = 1; i < n;) {
    const GatherNode& nd = nodes[i];
    const int q = at(nd.dx, nd.dy);
    const int pq = P[q];
    if (pq > nd.last_plane) { ++i; continue; }                          // the ray goes on
    const int src = 3 * (pq >= nd.first_plane ? q : at(nd.pdx, nd.pdy));  // hit : disocclusion
    r += nd.weight * I[src];
    g += nd.weight * I[src + 1];
    b += nd.weight * I[src + 2];
    i = nd.end;
  }
  out[0] = r; out[1] = g; out[2] = b;
}

// A packet of kLanes horizontally adjacent pixels walks the tree together.
// Their cells at any node are kLanes adjacent bytes of the plane map and
// adjacent floats of each colour plane, so every access is a plain vector
// load. A lane mask says which pixels' rays are still going at the current
// node; a node's subtree is skipped when no lane continues into it, and a
// stack restores the mask on leaving a subtree. Each lane adds the same terms
// in the same order, with the same roundings (no FMA contraction), as
// GatherPixelClamped, so both give bit-identical pixels.
//
// Levels no ray can stop at are skipped: if every cell within the tree's
// reach of the packet lies on plane m or beyond (the plane map min-filtered
// over the reach, `min_plane`), every ray passes planes 0..m-1, so the walk
// starts at the nodes of plane m (`roots`, in preorder): the same terms in the
// same order, without the tests that cannot fire. On a smooth background this
// removes most of the work.
// Runs on one path: at most one per plane.
constexpr int kMaxRunDepth = 255;

#if defined(__AVX512F__) && defined(__AVX512BW__) && defined(__AVX512VL__)
constexpr int kLanes = 16;
inline void GatherPacket(const GatherNode* nodes, const int32_t* roots, int root_count, const float* R,
                         const float* G, const float* B, const uint8_t* P, int c, float* out) {
  // go[d]: lanes whose rays reach the children of the current run at depth
  // d - 1. In preorder a run's parent is the last run visited one level up,
  // so go[depth] is the run's lane mask: no stack is needed.
  __mmask16 go[kMaxRunDepth + 2];
  __m512 r = _mm512_setzero_ps(), g = _mm512_setzero_ps(), b = _mm512_setzero_ps();
  for (int ri = 0; ri < root_count; ++ri) {
    const int first = roots[ri], last = nodes[first].end;
    go[nodes[first].depth] = 0xFFFF;
    for (int i = first; i < last;) {
      const GatherNode& nd = nodes[i];
      const __mmask16 mask = go[nd.depth];
      // The 16 plane bytes compared as bytes (AVX-512 BW/VL).
      const __m128i pq = _mm_loadu_si128(reinterpret_cast<const __m128i*>(P + c + nd.off));
      const __mmask16 stop = _mm_mask_cmple_epu8_mask(mask, pq, _mm_set1_epi8(static_cast<char>(nd.last_plane)));
      if (stop) {
        // hit where P >= k1, else disocclusion
        const __mmask16 hit = _mm_mask_cmpge_epu8_mask(stop, pq, _mm_set1_epi8(static_cast<char>(nd.first_plane)));
        const int h = c + nd.off, p = c + nd.parent_off;
        const __m512 w = _mm512_set1_ps(nd.weight);
        __m512 rr = _mm512_loadu_ps(R + h), gg = _mm512_loadu_ps(G + h), bb = _mm512_loadu_ps(B + h);
        const __mmask16 disoccluded = stop & ~hit;
        if (disoccluded) {  // rare: only at depth edges
          rr = _mm512_mask_loadu_ps(rr, disoccluded, R + p);
          gg = _mm512_mask_loadu_ps(gg, disoccluded, G + p);
          bb = _mm512_mask_loadu_ps(bb, disoccluded, B + p);
        }
        r = _mm512_mask_add_ps(r, stop, r, _mm512_mul_ps(w, rr));
        g = _mm512_mask_add_ps(g, stop, g, _mm512_mul_ps(w, gg));
        b = _mm512_mask_add_ps(b, stop, b, _mm512_mul_ps(w, bb));
      }
      const __mmask16 next = mask & ~stop;
      go[nd.depth + 1] = next;
      i = next ? i + 1 : nd.end;
    }
  }
  alignas(64) float lanes[3][kLanes];
  _mm512_store_ps(lanes[0], r);
  _mm512_store_ps(lanes[1], g);
  _mm512_store_ps(lanes[2], b);
  for (int l = 0; l < kLanes; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * l + ch] = lanes[ch][l];
}
#elif defined(__AVX2__)
constexpr int kLanes = 8;
inline void GatherPacket(const GatherNode* nodes, const int32_t* roots, int root_count, const float* R,
                         const float* G, const float* B, const uint8_t* P, int c, float* out) {
  __m256i go[kMaxRunDepth + 2];
  __m256 r = _mm256_setzero_ps(), g = _mm256_setzero_ps(), b = _mm256_setzero_ps();
  for (int ri = 0; ri < root_count; ++ri) {
    const int first = roots[ri], last = nodes[first].end;
    go[nodes[first].depth] = _mm256_set1_epi32(-1);
    for (int i = first; i < last;) {
      const GatherNode& nd = nodes[i];
      const __m256i mask = go[nd.depth];
      const __m256i pq = _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(P + c + nd.off)));
      const __m256i beyond = _mm256_cmpgt_epi32(pq, _mm256_set1_epi32(nd.last_plane));
      const __m256i stop = _mm256_andnot_si256(beyond, mask);
      if (!_mm256_testz_si256(stop, stop)) {
        // hit where P >= k1 (not k1 > P), else disocclusion
        const __m256 hit = _mm256_castsi256_ps(
            _mm256_xor_si256(_mm256_cmpgt_epi32(_mm256_set1_epi32(nd.first_plane), pq), _mm256_set1_epi32(-1)));
        const __m256 keep = _mm256_castsi256_ps(stop);
        const int h = c + nd.off, p = c + nd.parent_off;
        const __m256 w = _mm256_set1_ps(nd.weight);
        auto term = [&](const float* ch) {
          const __m256 v = _mm256_blendv_ps(_mm256_loadu_ps(ch + p), _mm256_loadu_ps(ch + h), hit);
          return _mm256_and_ps(_mm256_mul_ps(w, v), keep);
        };
        // Adding +0 to a lane leaves it unchanged, so masked-off lanes are unaffected.
        r = _mm256_add_ps(r, term(R));
        g = _mm256_add_ps(g, term(G));
        b = _mm256_add_ps(b, term(B));
      }
      const __m256i next = _mm256_and_si256(mask, beyond);
      go[nd.depth + 1] = next;
      i = _mm256_testz_si256(next, next) ? nd.end : i + 1;
    }
  }
  alignas(32) float lanes[3][kLanes];
  _mm256_store_ps(lanes[0], r);
  _mm256_store_ps(lanes[1], g);
  _mm256_store_ps(lanes[2], b);
  for (int l = 0; l < kLanes; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * l + ch] = lanes[ch][l];
}
#else
constexpr int kLanes = 0;  // no SIMD: every pixel takes the scalar walk
#endif

}  // namespace

cv::Mat Gather(const LightGatheringTree& tree, const cv::Mat& color_in, const PlaneStack& stack,
               cv::Rect window, GatherMethod method) {
  window = ResolveWindow(window, tree, color_in, stack);
  Require(tree.plane_count <= 255, "at most 255 planes");
  const cv::Mat color = color_in.isContinuous() ? color_in : color_in.clone();
  const cv::Mat& planes = stack.index;
  const int W = color.cols, H = color.rows;
  const PackedTree packed = PackNodes(tree, W);
  const std::vector<GatherNode>& nodes = packed.nodes;
  const int mx = tree.MaxOffsetX(), my = tree.MaxOffsetY();
  const float* I = color.ptr<float>();
  const uint8_t* P = planes.ptr<uint8_t>();
  cv::Mat out(window.size(), CV_32FC3);
  // Planar colour for the packet path (one load per channel per node), the
  // plane map min-filtered over the tree's reach, and each plane's nodes.
  std::vector<cv::Mat> rgb;
  cv::Mat min_plane;
  if (method == GatherMethod::kPackets) {
    cv::split(color, rgb);
    cv::erode(planes, min_plane, cv::getStructuringElement(cv::MORPH_RECT, {2 * mx + 1, 2 * my + 1}), {-1, -1}, 1,
              cv::BORDER_REPLICATE);
  }

  tbb::parallel_for(tbb::blocked_range<int>(0, window.height), [&](const tbb::blocked_range<int>& rows) {
    for (int oy = rows.begin(); oy != rows.end(); ++oy) {
      const int cy = window.y + oy;
      float* o = out.ptr<float>(oy);
      int ox = 0;
      if (method == GatherMethod::kPackets && cy >= my && cy < H - my) {
        const float *R = rgb[0].ptr<float>(), *G = rgb[1].ptr<float>(), *B = rgb[2].ptr<float>();
        // Packets whose every cell lies inside the image need no clamping.
        const int x_lo = std::max(window.x, mx), x_hi = std::min(window.x + window.width, W - mx);
        for (; ox < x_lo - window.x; ++ox) GatherPixelClamped(nodes, I, P, W, H, window.x + ox, cy, o + 3 * ox);
#if defined(__AVX512F__) || defined(__AVX2__)
        for (; window.x + ox + kLanes <= x_hi; ox += kLanes) {
          const int c = cy * W + window.x + ox;
          const uint8_t* reach = min_plane.ptr<uint8_t>() + c;
          const int m = *std::min_element(reach, reach + kLanes);
          const std::vector<int32_t>& roots = packed.by_plane[m];
          GatherPacket(nodes.data(), roots.data(), static_cast<int>(roots.size()), R, G, B, P, c, o + 3 * ox);
        }
#else
        (void)R; (void)G; (void)B; (void)x_hi;
#endif
      }
      for (; ox < window.width; ++ox) GatherPixelClamped(nodes, I, P, W, H, window.x + ox, cy, o + 3 * ox);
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

cv::Mat GatherRecursive(const LightGatheringTree& tree, const cv::Mat& color, const PlaneStack& stack,
                        cv::Rect window) {
  window = ResolveWindow(window, tree, color, stack);
  const cv::Mat& planes = stack.index;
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
