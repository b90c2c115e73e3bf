#include "hbrb/core/dbow2_order.h"

#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "hbrb/util/error.h"

namespace hbrb {

void NumberNodesInDbow2Order(TreeSpec* spec_in) {
  const TreeSpec& spec = *spec_in;
  // Children lists in order of appearance; index spec.nodes.size() is the root.
  const std::size_t n = spec.nodes.size();
  const std::size_t root = n;
  std::unordered_map<NodeId, std::size_t> index_of;
  index_of.reserve(n * 2);
  for (std::size_t i = 0; i < n; ++i) index_of.emplace(spec.nodes[i].id, i);
  std::vector<std::size_t> child_count(n + 1, 0);
  std::vector<std::size_t> parent_index(n + 1, root);
  for (std::size_t i = 0; i < n; ++i) {
    NodeId parent = spec.nodes[i].parent;
    if (parent == 0) {
      parent_index[i] = root;
    } else {
      auto it = index_of.find(parent);
      if (it == index_of.end()) {
        throw Error(ErrorCode::kInternal, "tree spec: node " + std::to_string(spec.nodes[i].id) +
                                              " has an unknown parent");
      }
      parent_index[i] = it->second;
    }
    ++child_count[parent_index[i]];
  }
  std::vector<std::size_t> first_child(n + 2, 0);
  for (std::size_t i = 0; i <= n; ++i) first_child[i + 1] = first_child[i] + child_count[i];
  std::vector<std::size_t> children(n);
  std::vector<std::size_t> next_free = first_child;
  for (std::size_t i = 0; i < n; ++i) children[next_free[parent_index[i]]++] = i;

  // DBoW2 order: number all children of a node, then descend into each child.
  TreeSpec out;
  out.k = spec.k;
  out.L = spec.L;
  out.scoring = spec.scoring;
  out.weighting = spec.weighting;
  out.nodes.reserve(n);
  std::vector<NodeId> new_id(n + 1, 0);
  std::vector<std::size_t> stack = {root};
  while (!stack.empty()) {
    std::size_t node = stack.back();
    stack.pop_back();
    for (std::size_t c = first_child[node]; c < first_child[node + 1]; ++c) {
      NodeRecord record = spec.nodes[children[c]];
      new_id[children[c]] = static_cast<NodeId>(out.nodes.size() + 1);
      record.id = new_id[children[c]];
      record.parent = new_id[node];
      out.nodes.push_back(record);
    }
    // Pushed in reverse so that the first child is descended into first.
    for (std::size_t c = first_child[node + 1]; c > first_child[node]; --c) {
      stack.push_back(children[c - 1]);
    }
  }
  if (out.nodes.size() != n) {
    throw Error(ErrorCode::kInternal, "tree spec: nodes not reachable from the root");
  }
  *spec_in = std::move(out);
}

}  // namespace hbrb
