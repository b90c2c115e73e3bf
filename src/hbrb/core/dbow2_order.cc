#include "hbrb/core/dbow2_order.h"

#include <algorithm>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "hbrb/util/error.h"

namespace hbrb {

std::vector<NodeId> Dbow2NodeIds(const std::vector<std::uint32_t>& parent) {
  const std::size_t n = parent.size();
  if (n == 0) return {};
  // Children lists in index order (counting sort by parent).
  std::vector<std::size_t> first_child(n + 1, 0);
  for (std::size_t i = 1; i < n; ++i) {
    if (parent[i] >= n || parent[i] == i) {
      throw Error(ErrorCode::kInternal,
                  "tree: node " + std::to_string(i) + " has an unknown parent");
    }
    ++first_child[parent[i] + 1];
  }
  for (std::size_t i = 0; i < n; ++i) first_child[i + 1] += first_child[i];
  std::vector<std::uint32_t> children(n > 0 ? n - 1 : 0);
  std::vector<std::size_t> next_free(first_child.begin(), first_child.end() - 1);
  for (std::size_t i = 1; i < n; ++i)
    children[next_free[parent[i]]++] = static_cast<std::uint32_t>(i);

  // All children of a node get consecutive ids, then each child is descended
  // into, the first child first.
  std::vector<NodeId> id(n, 0);
  NodeId next = 1;
  std::vector<std::uint32_t> stack = {0};
  while (!stack.empty()) {
    const std::uint32_t node = stack.back();
    stack.pop_back();
    for (std::size_t c = first_child[node]; c < first_child[node + 1]; ++c)
      id[children[c]] = next++;
    // Pushed in reverse so that the first child is descended into first.
    for (std::size_t c = first_child[node + 1]; c > first_child[node]; --c) {
      stack.push_back(children[c - 1]);
    }
  }
  if (next != n) throw Error(ErrorCode::kInternal, "tree: nodes not reachable from the root");
  return id;
}

void NumberNodesInDbow2Order(TreeSpec* spec) {
  const std::size_t n = spec->nodes.size();
  std::unordered_map<NodeId, std::uint32_t> index_of;  // Node id -> index (root 0, node j j+1).
  index_of.reserve(n * 2);
  for (std::size_t j = 0; j < n; ++j) {
    if (!index_of.emplace(spec->nodes[j].id, static_cast<std::uint32_t>(j + 1)).second) {
      throw Error(ErrorCode::kInternal,
                  "tree spec: node id " + std::to_string(spec->nodes[j].id) + " appears twice");
    }
  }
  std::vector<std::uint32_t> parent(n + 1, 0);
  for (std::size_t j = 0; j < n; ++j) {
    const NodeId parent_id = spec->nodes[j].parent;
    if (parent_id == 0) continue;
    const auto it = index_of.find(parent_id);
    if (it == index_of.end()) {
      throw Error(ErrorCode::kInternal, "tree spec: node " + std::to_string(spec->nodes[j].id) +
                                            " has an unknown parent");
    }
    parent[j + 1] = it->second;
  }
  const std::vector<NodeId> id = Dbow2NodeIds(parent);
  std::vector<NodeRecord> numbered(n);
  for (std::size_t j = 0; j < n; ++j) {
    NodeRecord record = spec->nodes[j];
    record.id = id[j + 1];
    record.parent = id[parent[j + 1]];
    numbered[record.id - 1] = record;
  }
  spec->nodes = std::move(numbered);
}

}  // namespace hbrb
