// Algorithm 2: the tree's gathers (light_gathering_tree.h) over its packed
// form (packed_tree.h): the one-pixel walk, the AVX2 and AVX-512 packet
// kernels (each compiled for its target whatever -march says, and chosen at
// run time by TreeKernel), and the paper's recursive form.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <immintrin.h>
#include <opencv2/imgproc.hpp>

#include <algorithm>

#include "core/cpu_features.h"
#include "core/error.h"
#include "lgt/light_gathering_tree.h"
#include "lgt/packed_tree.h"

namespace lgtsim {

namespace {

cv::Rect ResolveWindow(cv::Rect window, int plane_count, const cv::Mat& color, const PlaneStack& stack) {
  Require(color.type() == CV_32FC3, "gather needs float RGB");
  RequireStackOfSize(stack, color.size(), "the tree's gather");
  Require(plane_count == stack.count(), "the tree was built for " + std::to_string(plane_count) +
                                            " planes, the plane stack has " + std::to_string(stack.count()));
  const cv::Rect full(0, 0, color.cols, color.rows);
  if (window.empty()) return full;
  Require((window & full) == window, "the crop window lies outside the image");
  return window;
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
    if (pq > nd.last_plane) {
      ++i;
      continue;
    }                                                                     // the ray goes on
    const int src = 3 * (pq >= nd.first_plane ? q : at(nd.pdx, nd.pdy));  // hit : disocclusion
    r += nd.weight * I[src];
    g += nd.weight * I[src + 1];
    b += nd.weight * I[src + 2];
    i = nd.end;
  }
  out[0] = r;
  out[1] = g;
  out[2] = b;
}

// A packet of 16 (AVX-512) or 8 (AVX2) horizontally adjacent pixels walks the
// tree together. Their cells at any node are adjacent bytes of the plane map and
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

#define LGTSIM_TREE_AVX512 __attribute__((target("avx512f,avx512bw,avx512vl")))
#define LGTSIM_TREE_AVX2 __attribute__((target("avx2")))

LGTSIM_TREE_AVX512 void GatherPacket16(const GatherNode* nodes, const int32_t* roots, int root_count,
                                       const float* R, const float* G, const float* B, const uint8_t* P,
                                       int c, float* out) {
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
      const __mmask16 stop =
          _mm_mask_cmple_epu8_mask(mask, pq, _mm_set1_epi8(static_cast<char>(nd.last_plane)));
      if (stop) {
        // hit where P >= k1, else disocclusion
        const __mmask16 hit =
            _mm_mask_cmpge_epu8_mask(stop, pq, _mm_set1_epi8(static_cast<char>(nd.first_plane)));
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
  alignas(64) float lanes[3][16];
  _mm512_store_ps(lanes[0], r);
  _mm512_store_ps(lanes[1], g);
  _mm512_store_ps(lanes[2], b);
  for (int l = 0; l < 16; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * l + ch] = lanes[ch][l];
}
// w * (hit ? ch[h] : ch[p]) on the lanes in `keep`, +0 elsewhere.
LGTSIM_TREE_AVX2 inline __m256 Term8(const float* ch, int h, int p, __m256 hit, __m256 keep, __m256 w) {
  const __m256 v = _mm256_blendv_ps(_mm256_loadu_ps(ch + p), _mm256_loadu_ps(ch + h), hit);
  return _mm256_and_ps(_mm256_mul_ps(w, v), keep);
}

LGTSIM_TREE_AVX2 void GatherPacket8(const GatherNode* nodes, const int32_t* roots, int root_count,
                                    const float* R, const float* G, const float* B, const uint8_t* P, int c,
                                    float* out) {
  __m256i go[kMaxRunDepth + 2];
  __m256 r = _mm256_setzero_ps(), g = _mm256_setzero_ps(), b = _mm256_setzero_ps();
  for (int ri = 0; ri < root_count; ++ri) {
    const int first = roots[ri], last = nodes[first].end;
    go[nodes[first].depth] = _mm256_set1_epi32(-1);
    for (int i = first; i < last;) {
      const GatherNode& nd = nodes[i];
      const __m256i mask = go[nd.depth];
      const __m256i pq =
          _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(P + c + nd.off)));
      const __m256i beyond = _mm256_cmpgt_epi32(pq, _mm256_set1_epi32(nd.last_plane));
      const __m256i stop = _mm256_andnot_si256(beyond, mask);
      if (!_mm256_testz_si256(stop, stop)) {
        // hit where P >= k1 (not k1 > P), else disocclusion
        const __m256 hit = _mm256_castsi256_ps(_mm256_xor_si256(
            _mm256_cmpgt_epi32(_mm256_set1_epi32(nd.first_plane), pq), _mm256_set1_epi32(-1)));
        const __m256 keep = _mm256_castsi256_ps(stop);
        const int h = c + nd.off, p = c + nd.parent_off;
        const __m256 w = _mm256_set1_ps(nd.weight);
        // Adding +0 to a lane leaves it unchanged, so masked-off lanes are unaffected.
        r = _mm256_add_ps(r, Term8(R, h, p, hit, keep, w));
        g = _mm256_add_ps(g, Term8(G, h, p, hit, keep, w));
        b = _mm256_add_ps(b, Term8(B, h, p, hit, keep, w));
      }
      const __m256i next = _mm256_and_si256(mask, beyond);
      go[nd.depth + 1] = next;
      i = _mm256_testz_si256(next, next) ? nd.end : i + 1;
    }
  }
  alignas(32) float lanes[3][8];
  _mm256_store_ps(lanes[0], r);
  _mm256_store_ps(lanes[1], g);
  _mm256_store_ps(lanes[2], b);
  for (int l = 0; l < 8; ++l)
    for (int ch = 0; ch < 3; ++ch) out[3 * l + ch] = lanes[ch][l];
}

// One packet kernel: its lane count of adjacent pixels from linear index c.
using PacketKernel = void (*)(const GatherNode* nodes, const int32_t* roots, int root_count, const float* R,
                              const float* G, const float* B, const uint8_t* P, int c, float* out);
struct KernelChoice {
  int lanes = 0;  // 0: every pixel takes the one-pixel walk
  PacketKernel packet = nullptr;
};

KernelChoice Choose(TreeKernel kernel) {
  if (kernel == TreeKernel::kAuto)
    kernel = CpuHasAvx512() ? TreeKernel::kAvx512 : CpuHasAvx2() ? TreeKernel::kAvx2 : TreeKernel::kScalar;
  Require(TreeKernelAvailable(kernel),
          std::string("this CPU lacks the instructions of the tree's ") + Name(kernel) + " kernel");
  switch (kernel) {
    case TreeKernel::kAvx512: return {16, &GatherPacket16};
    case TreeKernel::kAvx2: return {8, &GatherPacket8};
    default: return {};
  }
}

// The gather of one output row: clamped pixels at the ends, packets of
// interior pixels (every cell inside the image) between.
struct RowGather {
  const PackedTree& packed;
  const float *I, *R, *G, *B;
  const uint8_t *P, *min_plane;
  int W, H;
  KernelChoice kernel;

  void Row(cv::Rect window, int cy, float* o) const {
    const std::vector<GatherNode>& nodes = packed.nodes;
    const int mx = packed.max_dx, my = packed.max_dy;
    int ox = 0;
    if (kernel.lanes > 0 && cy >= my && cy < H - my) {
      const int x_lo = std::max(window.x, mx), x_hi = std::min(window.x + window.width, W - mx);
      for (; ox < x_lo - window.x; ++ox) GatherPixelClamped(nodes, I, P, W, H, window.x + ox, cy, o + 3 * ox);
      for (; window.x + ox + kernel.lanes <= x_hi; ox += kernel.lanes) {
        const int c = cy * W + window.x + ox;
        const int m = *std::min_element(min_plane + c, min_plane + c + kernel.lanes);
        const std::vector<int32_t>& roots = packed.by_plane[m];
        kernel.packet(nodes.data(), roots.data(), static_cast<int>(roots.size()), R, G, B, P, c, o + 3 * ox);
      }
    }
    for (; ox < window.width; ++ox) GatherPixelClamped(nodes, I, P, W, H, window.x + ox, cy, o + 3 * ox);
  }
};

}  // namespace

const char* Name(TreeKernel kernel) {
  switch (kernel) {
    case TreeKernel::kAuto: return "auto";
    case TreeKernel::kScalar: return "scalar";
    case TreeKernel::kAvx2: return "avx2";
    case TreeKernel::kAvx512: return "avx512";
  }
  return "?";
}

bool TreeKernelAvailable(TreeKernel kernel) {
  switch (kernel) {
    case TreeKernel::kAvx2: return CpuHasAvx2();
    case TreeKernel::kAvx512: return CpuHasAvx512();
    default: return true;
  }
}

cv::Mat Gather(const PackedTree& packed, const cv::Mat& color_in, const PlaneStack& stack, cv::Rect window,
               TreeKernel kernel) {
  window = ResolveWindow(window, packed.plane_count, color_in, stack);
  Require(packed.width == color_in.cols, "the tree was packed for images " + std::to_string(packed.width) +
                                             " px wide, the image is " + std::to_string(color_in.cols));
  const KernelChoice choice = Choose(kernel);
  const cv::Mat color = color_in.isContinuous() ? color_in : color_in.clone();
  const cv::Mat& planes = stack.index;
  const int W = color.cols, H = color.rows, mx = packed.max_dx, my = packed.max_dy;
  // Planar colour for the packet kernels (one load per channel per node) and
  // the plane map min-filtered over the tree's reach.
  // (New matrices: the stack's map is shared and must not be written.)
  std::vector<cv::Mat> rgb;
  cv::Mat min_plane;
  RowGather rows{packed, color.ptr<float>(), nullptr, nullptr, nullptr, planes.ptr<uint8_t>(), nullptr, W, H,
                 choice};
  if (choice.lanes > 0) {
    cv::split(color, rgb);
    cv::erode(planes, min_plane, cv::getStructuringElement(cv::MORPH_RECT, {2 * mx + 1, 2 * my + 1}),
              {-1, -1}, 1, cv::BORDER_REPLICATE);
    rows.R = rgb[0].ptr<float>();
    rows.G = rgb[1].ptr<float>();
    rows.B = rgb[2].ptr<float>();
    rows.min_plane = min_plane.ptr<uint8_t>();
  }
  cv::Mat out(window.size(), CV_32FC3);
  tbb::parallel_for(tbb::blocked_range<int>(0, window.height), [&](const tbb::blocked_range<int>& r) {
    for (int oy = r.begin(); oy != r.end(); ++oy) rows.Row(window, window.y + oy, out.ptr<float>(oy));
  });
  return out;
}

cv::Mat Gather(const LightGatheringTree& tree, const cv::Mat& color, const PlaneStack& stack, cv::Rect window,
               TreeKernel kernel) {
  return Gather(PackTree(tree, color.cols), color, stack, window, kernel);
}

namespace {

struct RecursiveGather {
  const LightGatheringTree& t;
  const cv::Mat& color;
  const cv::Mat& planes;
  const std::vector<std::vector<int>>& children;
  int cx = 0, cy = 0;

  cv::Vec3f Color(int dx, int dy) const {
    return color.at<cv::Vec3f>(std::clamp(cy + dy, 0, color.rows - 1),
                               std::clamp(cx + dx, 0, color.cols - 1));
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
  window = ResolveWindow(window, tree.plane_count, color, stack);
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
