// DBoW2's node numbering, the one implementation of it (the ORB-SLAM writers,
// the FBoW reader and the trainer all number through it).
#pragma once

#include <cstdint>
#include <vector>

#include "hbrb/core/vocabulary.h"

namespace hbrb {

// DBoW2's ids for a tree given by parent links: node 0 is the root, node i's
// parent is parent[i] (parent[0] is ignored), and the children of a node are
// ordered by index. The root is 0, all children of a node get consecutive
// ids, then the first child's subtree is numbered, then the second's, and so
// on. Throws Error (kInternal) for a parent out of range or a node not
// reachable from the root.
std::vector<NodeId> Dbow2NodeIds(const std::vector<std::uint32_t>& parent);

// Renumbers the nodes of `spec` with Dbow2NodeIds. Siblings keep
// their order of appearance in spec->nodes (so quantisation is unchanged);
// parent links are remapped and spec->nodes is left sorted by the new ids.
// Word ids are not touched. The input ids only need to be unique, with parent
// 0 for the children of the root. Throws Error (kInternal) naming the node
// when a parent is unknown or a node is not reachable from the root.
void NumberNodesInDbow2Order(TreeSpec* spec);

}  // namespace hbrb
