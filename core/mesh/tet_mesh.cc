#include "core/mesh/tet_mesh.h"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <limits>
#include <numeric>
#include <string>
#include <tuple>
#include <utility>

namespace softservo {
namespace {

std::string Fmt(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

std::string NodeText(const Eigen::Matrix3Xd& nodes, int32_t i) {
  return "(" + Fmt(nodes(0, i)) + ", " + Fmt(nodes(1, i)) + ", " + Fmt(nodes(2, i)) + ")";
}

std::string TetText(const std::array<int32_t, 4>& t) {
  return "[" + std::to_string(t[0]) + ", " + std::to_string(t[1]) + ", " +
         std::to_string(t[2]) + ", " + std::to_string(t[3]) + "]";
}

// Union-find with path halving; union by smaller root index keeps roots deterministic.
struct DisjointSets {
  std::vector<int32_t> parent;
  explicit DisjointSets(int32_t n) : parent(n) { std::iota(parent.begin(), parent.end(), 0); }
  int32_t Find(int32_t x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  }
  void Unite(int32_t a, int32_t b) {
    a = Find(a);
    b = Find(b);
    if (a == b) return;
    if (a < b) std::swap(a, b);
    parent[a] = b;
  }
};

// Finds the pair (i, j), j < i, of nodes closer than `tolerance` with the smallest i
// (then smallest j). Uses a uniform grid of cell size >= tolerance stored as a sorted
// array of (cell, index): O(n log n). Returns {-1, -1} if there is none.
std::pair<int32_t, int32_t> FindDuplicateNodes(const Eigen::Matrix3Xd& nodes, double tolerance,
                                               double bbox_diagonal) {
  const int32_t n = static_cast<int32_t>(nodes.cols());
  std::pair<int32_t, int32_t> best{-1, -1};
  auto consider = [&](int32_t i, int32_t j) {  // i > j
    if (best.first < 0 || i < best.first || (i == best.first && j < best.second)) best = {i, j};
  };
  if (n < 2) return best;
  if (!(tolerance > 0.0)) {
    // Exact duplicates only: lexicographic sort of coordinates.
    std::vector<int32_t> order(n);
    std::iota(order.begin(), order.end(), 0);
    auto key = [&](int32_t i) { return std::make_tuple(nodes(0, i), nodes(1, i), nodes(2, i), i); };
    std::sort(order.begin(), order.end(), [&](int32_t a, int32_t b) { return key(a) < key(b); });
    for (int32_t k = 1; k < n; ++k) {
      const int32_t a = order[k - 1], b = order[k];
      if (nodes.col(a) == nodes.col(b)) consider(std::max(a, b), std::min(a, b));
    }
    return best;
  }
  // Cell size >= tolerance so that any close pair lies in adjacent cells; bounded below
  // so that cell coordinates stay well inside int64.
  const double cell = std::max(tolerance, bbox_diagonal * 1e-12);
  const Eigen::Vector3d lo = nodes.rowwise().minCoeff();
  using Cell = std::array<int64_t, 3>;
  std::vector<std::pair<Cell, int32_t>> grid(n);
  for (int32_t i = 0; i < n; ++i) {
    Cell c;
    for (int d = 0; d < 3; ++d) c[d] = static_cast<int64_t>(std::floor((nodes(d, i) - lo[d]) / cell));
    grid[i] = {c, i};
  }
  std::sort(grid.begin(), grid.end());
  const double tol2 = tolerance * tolerance;
  for (int32_t k = 0; k < n; ++k) {
    const auto& [c, i] = grid[k];
    // Scan the 3x3 columns (dx, dy) over z cells cz-1..cz+1: contiguous in the sort order.
    for (int64_t dx = -1; dx <= 1; ++dx) {
      for (int64_t dy = -1; dy <= 1; ++dy) {
        const Cell first{c[0] + dx, c[1] + dy, c[2] - 1};
        const Cell last{c[0] + dx, c[1] + dy, c[2] + 1};
        auto it = std::lower_bound(grid.begin(), grid.end(), std::make_pair(first, int32_t{-1}));
        for (; it != grid.end() && it->first <= last; ++it) {
          const int32_t j = it->second;
          if (j >= i) continue;  // each pair once, as (larger, smaller)
          if ((nodes.col(i) - nodes.col(j)).squaredNorm() < tol2) consider(i, j);
        }
      }
    }
  }
  return best;
}

using Face = std::array<int32_t, 3>;

}  // namespace

double TetSignedVolume(const Eigen::Matrix3Xd& nodes, const std::array<int32_t, 4>& tet) {
  const Eigen::Vector3d a = nodes.col(tet[0]);
  const Eigen::Vector3d e1 = nodes.col(tet[1]) - a;
  const Eigen::Vector3d e2 = nodes.col(tet[2]) - a;
  const Eigen::Vector3d e3 = nodes.col(tet[3]) - a;
  return e1.dot(e2.cross(e3)) / 6.0;
}

TetMesh BuildTetMesh(Eigen::Matrix3Xd nodes, std::vector<std::array<int32_t, 4>> tets,
                     double duplicate_tolerance) {
  const int64_t num_nodes_64 = nodes.cols();
  if (num_nodes_64 > std::numeric_limits<int32_t>::max())
    throw MeshError("mesh has " + std::to_string(num_nodes_64) + " nodes, more than int32 allows");
  const int32_t num_nodes = static_cast<int32_t>(num_nodes_64);
  if (num_nodes < 4) throw MeshError("mesh has " + std::to_string(num_nodes) + " nodes, expected at least 4");
  if (tets.empty()) throw MeshError("mesh has no tets, expected at least 1");
  for (int32_t i = 0; i < num_nodes; ++i) {
    if (!nodes.col(i).allFinite())
      throw MeshError("node " + std::to_string(i) + " has a non-finite coordinate " + NodeText(nodes, i));
  }

  // Indices: range and repetition.
  for (size_t t = 0; t < tets.size(); ++t) {
    const auto& tet = tets[t];
    for (int k = 0; k < 4; ++k) {
      if (tet[k] < 0 || tet[k] >= num_nodes)
        throw MeshError("tet " + std::to_string(t) + " references node " + std::to_string(tet[k]) +
                        ", mesh has " + std::to_string(num_nodes) + " nodes");
    }
    for (int k = 0; k < 4; ++k) {
      for (int l = k + 1; l < 4; ++l) {
        if (tet[k] == tet[l])
          throw MeshError("tet " + std::to_string(t) + " repeats node " + std::to_string(tet[k]) +
                          " (nodes " + TetText(tet) + "), expected 4 distinct nodes");
      }
    }
  }

  const Eigen::Vector3d lo = nodes.rowwise().minCoeff();
  const Eigen::Vector3d hi = nodes.rowwise().maxCoeff();
  const double diagonal = (hi - lo).norm();

  // Duplicate nodes (before the volume check: a duplicate usually makes flat tets).
  const auto [dup, dup_of] = FindDuplicateNodes(nodes, duplicate_tolerance, diagonal);
  if (dup >= 0) {
    throw MeshError("node " + std::to_string(dup) + " duplicates node " + std::to_string(dup_of) +
                    " (distance " + Fmt((nodes.col(dup) - nodes.col(dup_of)).norm()) +
                    " m, tolerance " + Fmt(duplicate_tolerance) + " m) at " + NodeText(nodes, dup));
  }

  // Unused nodes.
  std::vector<uint8_t> used(num_nodes, 0);
  for (const auto& tet : tets)
    for (int32_t v : tet) used[v] = 1;
  for (int32_t i = 0; i < num_nodes; ++i) {
    if (!used[i])
      throw MeshError("node " + std::to_string(i) + " is used by no tet (at " + NodeText(nodes, i) +
                      "), expected every node in at least one tet");
  }

  // Orientation and degenerate tets.
  const double min_volume = 1e-12 * diagonal * diagonal * diagonal;
  std::vector<double> tet_volume(tets.size());
  for (size_t t = 0; t < tets.size(); ++t) {
    double v = TetSignedVolume(nodes, tets[t]);
    if (!(std::abs(v) >= min_volume) || v == 0.0) {
      throw MeshError("tet " + std::to_string(t) + " has zero volume (" + Fmt(v) + " m^3, nodes " +
                      TetText(tets[t]) + ", expected |volume| >= " + Fmt(min_volume) +
                      " m^3 = 1e-12 * bbox diagonal^3)");
    }
    if (v < 0.0) {
      std::swap(tets[t][2], tets[t][3]);
      v = -v;
    }
    tet_volume[t] = v;
  }

  // Connectivity.
  DisjointSets sets(num_nodes);
  for (const auto& tet : tets)
    for (int k = 1; k < 4; ++k) sets.Unite(tet[0], tet[k]);
  int32_t components = 0;
  int32_t first_disconnected = -1;
  for (int32_t i = 0; i < num_nodes; ++i) {
    const int32_t root = sets.Find(i);
    if (root == i) ++components;
    if (first_disconnected < 0 && root != sets.Find(0)) first_disconnected = i;
  }
  if (components > 1) {
    throw MeshError("mesh has " + std::to_string(components) + " connected components; node " +
                    std::to_string(first_disconnected) + " is not connected to node 0");
  }

  TetMesh mesh;

  // Unique edges.
  static constexpr int kEdges[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
  mesh.edges.reserve(tets.size() * 6);
  for (const auto& tet : tets) {
    for (const auto& e : kEdges) {
      int32_t a = tet[e[0]], b = tet[e[1]];
      if (a > b) std::swap(a, b);
      mesh.edges.push_back({a, b});
    }
  }
  std::sort(mesh.edges.begin(), mesh.edges.end());
  mesh.edges.erase(std::unique(mesh.edges.begin(), mesh.edges.end()), mesh.edges.end());
  mesh.edges.shrink_to_fit();

  // Faces: key = sorted corners; boundary = key used by exactly one tet.
  struct FaceRef {
    Face key;
    int32_t tet;
    int8_t face;
    bool operator<(const FaceRef& o) const {
      return std::tie(key, tet, face) < std::tie(o.key, o.tet, o.face);
    }
  };
  std::vector<FaceRef> faces;
  faces.reserve(tets.size() * 4);
  for (size_t t = 0; t < tets.size(); ++t) {
    for (int8_t f = 0; f < 4; ++f) {
      Face key{tets[t][kTetFaces[f][0]], tets[t][kTetFaces[f][1]], tets[t][kTetFaces[f][2]]};
      std::sort(key.begin(), key.end());
      faces.push_back({key, static_cast<int32_t>(t), f});
    }
  }
  std::sort(faces.begin(), faces.end());
  for (size_t i = 0; i < faces.size();) {
    size_t j = i + 1;
    while (j < faces.size() && faces[j].key == faces[i].key) ++j;
    if (j - i == 1) {
      const auto& tet = tets[faces[i].tet];
      const auto& lf = kTetFaces[faces[i].face];
      mesh.boundary_triangles.push_back({tet[lf[0]], tet[lf[1]], tet[lf[2]]});
    } else if (j - i > 2) {
      const Face& k = faces[i].key;
      throw MeshError("face (" + std::to_string(k[0]) + ", " + std::to_string(k[1]) + ", " +
                      std::to_string(k[2]) + ") is shared by " + std::to_string(j - i) + " tets (tet " +
                      std::to_string(faces[i].tet) + ", tet " + std::to_string(faces[i + 1].tet) +
                      ", tet " + std::to_string(faces[i + 2].tet) + "), expected at most 2");
    }
    i = j;
  }

  // Boundary nodes.
  for (const auto& tri : mesh.boundary_triangles)
    for (int32_t v : tri) mesh.boundary_nodes.push_back(v);
  std::sort(mesh.boundary_nodes.begin(), mesh.boundary_nodes.end());
  mesh.boundary_nodes.erase(std::unique(mesh.boundary_nodes.begin(), mesh.boundary_nodes.end()),
                            mesh.boundary_nodes.end());

  // Lumped node volumes.
  mesh.node_volume = Eigen::VectorXd::Zero(num_nodes);
  for (size_t t = 0; t < tets.size(); ++t)
    for (int32_t v : tets[t]) mesh.node_volume[v] += 0.25 * tet_volume[t];

  mesh.nodes = std::move(nodes);
  mesh.tets = std::move(tets);
  return mesh;
}

TetMesh ReorderNodesForLocality(const TetMesh& mesh) {
  const int32_t n = mesh.num_nodes();
  if (n == 0) return mesh;
  // CSR adjacency from the (sorted) edge list: neighbours come out sorted by index.
  std::vector<int32_t> offset(n + 1, 0);
  for (const auto& e : mesh.edges) {
    ++offset[e[0] + 1];
    ++offset[e[1] + 1];
  }
  for (int32_t i = 0; i < n; ++i) offset[i + 1] += offset[i];
  std::vector<int32_t> adjacency(offset[n]);
  {
    std::vector<int32_t> fill(offset.begin(), offset.end() - 1);
    for (const auto& e : mesh.edges) {
      adjacency[fill[e[0]]++] = e[1];
      adjacency[fill[e[1]]++] = e[0];
    }
  }
  auto degree = [&](int32_t v) { return offset[v + 1] - offset[v]; };
  auto by_degree = [&](int32_t a, int32_t b) {
    return degree(a) != degree(b) ? degree(a) < degree(b) : a < b;
  };

  // BFS levels from `root`; returns the last level (farthest nodes) and its depth.
  std::vector<int32_t> level(n);
  auto bfs = [&](int32_t root, std::vector<int32_t>* last_level) {
    std::fill(level.begin(), level.end(), -1);
    std::vector<int32_t> frontier{root}, next;
    level[root] = 0;
    int32_t depth = 0;
    while (true) {
      next.clear();
      for (int32_t v : frontier)
        for (int32_t k = offset[v]; k < offset[v + 1]; ++k)
          if (level[adjacency[k]] < 0) {
            level[adjacency[k]] = depth + 1;
            next.push_back(adjacency[k]);
          }
      if (next.empty()) break;
      frontier.swap(next);
      ++depth;
    }
    *last_level = frontier;
    return depth;
  };

  // Pseudo-peripheral start node (George-Liu): begin at a min-degree node, move to the
  // min-degree node of the farthest level while the eccentricity grows.
  int32_t root = 0;
  for (int32_t v = 1; v < n; ++v)
    if (by_degree(v, root)) root = v;
  std::vector<int32_t> last;
  int32_t depth = bfs(root, &last);
  for (int iter = 0; iter < 8; ++iter) {
    const int32_t candidate = *std::min_element(last.begin(), last.end(), by_degree);
    std::vector<int32_t> candidate_last;
    const int32_t candidate_depth = bfs(candidate, &candidate_last);
    if (candidate_depth <= depth) break;
    root = candidate;
    depth = candidate_depth;
    last.swap(candidate_last);
  }

  // Cuthill-McKee from root (the mesh is connected, validated by BuildTetMesh).
  std::vector<int32_t> order;
  order.reserve(n);
  std::vector<uint8_t> visited(n, 0);
  std::vector<int32_t> neighbours;
  order.push_back(root);
  visited[root] = 1;
  for (size_t head = 0; head < order.size(); ++head) {
    const int32_t v = order[head];
    neighbours.clear();
    for (int32_t k = offset[v]; k < offset[v + 1]; ++k)
      if (!visited[adjacency[k]]) neighbours.push_back(adjacency[k]);
    std::sort(neighbours.begin(), neighbours.end(), by_degree);
    for (int32_t w : neighbours) {
      visited[w] = 1;
      order.push_back(w);
    }
    // Safety for a disconnected input (cannot come from BuildTetMesh): restart.
    if (head + 1 == order.size() && order.size() < static_cast<size_t>(n)) {
      for (int32_t w = 0; w < n; ++w)
        if (!visited[w]) {
          visited[w] = 1;
          order.push_back(w);
          break;
        }
    }
  }
  std::reverse(order.begin(), order.end());

  std::vector<int32_t> new_of_old(n);
  for (int32_t i = 0; i < n; ++i) new_of_old[order[i]] = i;
  Eigen::Matrix3Xd nodes(3, n);
  for (int32_t i = 0; i < n; ++i) nodes.col(i) = mesh.nodes.col(order[i]);
  std::vector<std::array<int32_t, 4>> tets(mesh.tets.size());
  for (size_t t = 0; t < tets.size(); ++t)
    for (int k = 0; k < 4; ++k) tets[t][k] = new_of_old[mesh.tets[t][k]];
  // Sort tets by their sorted new indices. Relabelling does not move any point, so each
  // tet keeps its (positive) orientation with its corner order unchanged.
  std::vector<std::array<int32_t, 4>> keys(tets.size());
  for (size_t t = 0; t < tets.size(); ++t) {
    keys[t] = tets[t];
    std::sort(keys[t].begin(), keys[t].end());
  }
  std::vector<int32_t> tet_order(tets.size());
  std::iota(tet_order.begin(), tet_order.end(), 0);
  std::sort(tet_order.begin(), tet_order.end(), [&](int32_t a, int32_t b) {
    return keys[a] != keys[b] ? keys[a] < keys[b] : a < b;
  });
  std::vector<std::array<int32_t, 4>> sorted_tets(tets.size());
  for (size_t t = 0; t < tets.size(); ++t) sorted_tets[t] = tets[tet_order[t]];
  // Duplicate check already passed on the same coordinates; 0 = exact-duplicates only.
  return BuildTetMesh(std::move(nodes), std::move(sorted_tets), 0.0);
}

}  // namespace softservo
