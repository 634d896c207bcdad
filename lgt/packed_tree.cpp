// PackTree (lgt/packed_tree.h): the tree's chains through one cell merged
// into runs, in preorder.
#include "lgt/packed_tree.h"

#include <algorithm>

#include "core/error.h"

namespace lgtsim {

PackedTree PackTree(const LightGatheringTree& t, int width) {
  Require(width >= 1, "the packed tree needs an image width >= 1, got " + std::to_string(width));
  Require(t.node_count() >= 1 && t.plane_count >= 1 && t.plane_count <= 255,
          "the tree to pack must have a root and 1 to 255 planes");
  PackedTree out;
  out.width = width;
  out.plane_count = t.plane_count;
  out.max_dx = t.MaxOffsetX();
  out.max_dy = t.MaxOffsetY();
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

}  // namespace lgtsim
