// The light-gathering tree packed for the gather (lgt/light_gathering_tree.h),
// built once per tree and image width by PackTree and read by every gather
// kernel (lgt/light_gathering_tree.h's Gather, TreeKernel).
//
// A chain of nodes on consecutive planes k1..k2 through the same cell, each
// the only child of the one before, is one run: the ray goes on past it iff
// P > k2, is hit on plane P iff k1 <= P <= k2 (it passed k1..P-1, where
// P > k), and is disoccluded iff P < k1 (as at the run's first plane). So a
// run is one test instead of k2 - k1 + 1, with the same terms in the same
// order as the paper's tree. Runs are stored in preorder like the tree; a
// run's `end` is one past its last descendant, so a walk that does not
// descend jumps there. Cell offsets are also stored linearly (dy * width +
// dx) for the interior packets, which is why a packing is for one width.
#pragma once
#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

#include "lgt/light_gathering_tree.h"

namespace lgtsim {

struct GatherNode {
  int32_t off, parent_off;  // linear pixel offsets of the run's cell and of its parent's
  float weight;
  int32_t end;  // one past the run's last descendant (preorder)
  int16_t dx, dy, pdx, pdy;
  int16_t first_plane, last_plane;  // k1, k2
  int16_t depth;                    // runs above it on its path (0 for the root's children)
};

struct PackedTree {
  std::vector<GatherNode> nodes;               // node 0 unused (the root)
  std::vector<std::vector<int32_t>> by_plane;  // runs whose [k1, k2] holds plane k, preorder
  int max_depth = 0;                           // deepest run (at most one run per plane on a path)
  int width = 0;                               // the image width the linear offsets are for
  int plane_count = 0;                         // NP of the tree
  int max_dx = 0, max_dy = 0;                  // the tree's MaxOffsetX / MaxOffsetY
};

// The runs of `tree` for images `image_width` pixels wide.
PackedTree PackTree(const LightGatheringTree& tree, int image_width);

// light_gathering_tree.h's Gather on a tree packed for the image's width.
cv::Mat Gather(const PackedTree& packed, const cv::Mat& color, const PlaneStack& stack, cv::Rect window = {},
               TreeKernel kernel = TreeKernel::kAuto);

}  // namespace lgtsim
