// The light-gathering tree (paper section 4.1-4.2, algorithms 1 and 2).
//
// Build (algorithm 1): every ray of the pupil grid is traced once, for the
// central pixel, through the depth planes; at plane k it falls in the cell
// CellAt(ray, D_k, f_px). Rays that share a cell and the same path so far
// share a node, whose weight is rays through it / NR. Level 0 is the root
// (offset 0, no plane); level l >= 1 is plane l - 1.
//
// The tree is stored flat, in depth-first preorder: node i's subtree is the
// index range [i, subtree_end[i]), so a traversal that does not descend jumps
// to subtree_end[i] and no pointers are chased.
//
// Gather (algorithm 2, with optics-model.md's rule), for output pixel c and a
// node on plane k: look at q = c + offset (clamped to the border), P = plane(q).
//   P == k: add weight * I(q)                       (hit)
//   P <  k: add weight * I(c + parent offset)       (disocclusion)
//   P >  k: visit the children                      (the ray goes on)
// The same tree serves every pixel (isoplanatic assumption). Gather runs over
// pixel rows in parallel with TBB; each pixel sums in a fixed order, so the
// result does not depend on the thread count. The gather walks the packed
// tree (lgt/packed_tree.h: a chain through one cell on consecutive planes is
// one run, one test), with packets of 16 (AVX-512) or 8 (AVX2) adjacent
// pixels walking it together and the planes no ray of a packet can stop at
// skipped; each pixel still adds the same terms in the same order, so every
// TreeKernel gives the same image bit for bit. GatherRecursive is the paper's
// literal recursive form, kept as the reference for tests and benchmarks.
// Build, pack and gather are tree_build.cpp, packed_tree.cpp, tree_gather.cpp.
#pragma once
#include <cstdint>
#include <opencv2/core.hpp>
#include <vector>

#include "core/eye.h"
#include "core/planes.h"
#include "core/pupil.h"

namespace lgtsim {

struct LightGatheringTree {
  int ray_count = 0;    // NR actually used
  int plane_count = 0;  // NP
  // Per node, preorder, node 0 the root.
  std::vector<int16_t> dx, dy;       // cell offset (columns right, rows down)
  std::vector<int32_t> parent;       // -1 for the root
  std::vector<int32_t> rays;         // rays through the node
  std::vector<float> weight;         // rays / NR
  std::vector<uint8_t> level;        // 0 root, l >= 1 plane l - 1
  std::vector<int32_t> subtree_end;  // one past the node's last descendant

  int node_count() const { return static_cast<int>(dx.size()); }
  std::vector<int> NodesPerLevel() const;
  // Largest |dx| and |dy| over all nodes: how far a pixel gathers from.
  int MaxOffsetX() const;
  int MaxOffsetY() const;
};

// Algorithm 1. `planes` give D_k; `focal_px` converts angles to pixels.
LightGatheringTree BuildTree(const Eye& eye, const PupilGrid& grid, const DepthPlanes& planes,
                             double focal_px);
// The same from explicit rays (each of weight 1 / rays.size()), in their order.
LightGatheringTree BuildTree(const std::vector<PupilRay>& rays, const DepthPlanes& planes, double focal_px);

// The gather's kernel, chosen at run time: kScalar is the straightforward
// one-pixel-at-a-time flat walk; kAvx2 and kAvx512 walk the tree with packets
// of 8 or 16 adjacent pixels; kAuto takes the widest the CPU has. Every
// kernel gives the same image bit for bit; one the CPU lacks is refused.
enum class TreeKernel { kAuto, kScalar, kAvx2, kAvx512 };
bool TreeKernelAvailable(TreeKernel kernel);
const char* Name(TreeKernel kernel);  // "auto", "scalar", "avx2", "avx512"

// Algorithm 2 over the output window `window` (pixels of the full image; an
// empty rect means the whole image). `color` CV_32FC3 of the stack's size; the
// tree must have been built on the stack's planes. Returns a CV_32FC3 image of
// the window's size. Packs the tree first: to gather one tree many times,
// pack it once (lgt/packed_tree.h) and call that header's Gather.
cv::Mat Gather(const LightGatheringTree& tree, const cv::Mat& color, const PlaneStack& stack,
               cv::Rect window = {}, TreeKernel kernel = TreeKernel::kAuto);
// The paper's recursive GatherLight, literally, single pixel at a time.
cv::Mat GatherRecursive(const LightGatheringTree& tree, const cv::Mat& color, const PlaneStack& stack,
                        cv::Rect window = {});

}  // namespace lgtsim
