#include "core/perception/height_field.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace softservo {
namespace {

std::string Num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%g", v);
  return buf;
}

// A grid of cells (i, j), i along x, j along y; cell (i, j) covers
// [x0 + i c, x0 + (i + 1) c) x [y0 + j c, y0 + (j + 1) c).
struct Grid {
  int nx = 0, ny = 0;
  double x0 = 0, y0 = 0, cell = 0;
  int64_t Index(int i, int j) const { return static_cast<int64_t>(j) * nx + i; }
  bool Inside(int i, int j) const { return i >= 0 && j >= 0 && i < nx && j < ny; }
  int64_t size() const { return static_cast<int64_t>(nx) * ny; }
};

// Largest 4-connected component of `mask` (ties: the one met first in raster order).
std::vector<uint8_t> LargestComponent(const Grid& g, const std::vector<uint8_t>& mask) {
  std::vector<int32_t> label(static_cast<size_t>(g.size()), -1);
  std::vector<int64_t> stack;
  int best_label = -1;
  int64_t best_size = 0;
  int next_label = 0;
  for (int64_t start = 0; start < g.size(); ++start) {
    if (!mask[start] || label[start] >= 0) continue;
    const int l = next_label++;
    int64_t size = 0;
    stack.assign(1, start);
    label[start] = l;
    while (!stack.empty()) {
      const int64_t c = stack.back();
      stack.pop_back();
      ++size;
      const int i = static_cast<int>(c % g.nx), j = static_cast<int>(c / g.nx);
      const int di[4] = {1, -1, 0, 0}, dj[4] = {0, 0, 1, -1};
      for (int k = 0; k < 4; ++k) {
        const int a = i + di[k], b = j + dj[k];
        if (!g.Inside(a, b)) continue;
        const int64_t n = g.Index(a, b);
        if (mask[n] && label[n] < 0) {
          label[n] = l;
          stack.push_back(n);
        }
      }
    }
    if (size > best_size) {
      best_size = size;
      best_label = l;
    }
  }
  std::vector<uint8_t> out(mask.size(), 0);
  for (int64_t c = 0; c < g.size(); ++c) out[c] = (best_label >= 0 && label[c] == best_label) ? 1 : 0;
  return out;
}

// Dilation (grow = true) or erosion of `mask` by a (2r + 1)^2 square; outside the grid
// counts as empty.
std::vector<uint8_t> Morph(const Grid& g, const std::vector<uint8_t>& mask, int r, bool grow) {
  std::vector<uint8_t> out(mask.size(), 0);
  for (int j = 0; j < g.ny; ++j) {
    for (int i = 0; i < g.nx; ++i) {
      bool any = false, all = true;
      for (int b = j - r; b <= j + r; ++b) {
        for (int a = i - r; a <= i + r; ++a) {
          const bool set = g.Inside(a, b) && mask[g.Index(a, b)];
          any = any || set;
          all = all && set;
        }
      }
      out[g.Index(i, j)] = grow ? any : all;
    }
  }
  return out;
}

// Fills every hole: empty cells not 4-connected to the grid's border.
int FillHoles(const Grid& g, std::vector<uint8_t>& mask) {
  std::vector<uint8_t> outside(mask.size(), 0);
  std::vector<int64_t> stack;
  auto seed = [&](int i, int j) {
    const int64_t c = g.Index(i, j);
    if (!mask[c] && !outside[c]) {
      outside[c] = 1;
      stack.push_back(c);
    }
  };
  for (int i = 0; i < g.nx; ++i) {
    seed(i, 0);
    seed(i, g.ny - 1);
  }
  for (int j = 0; j < g.ny; ++j) {
    seed(0, j);
    seed(g.nx - 1, j);
  }
  while (!stack.empty()) {
    const int64_t c = stack.back();
    stack.pop_back();
    const int i = static_cast<int>(c % g.nx), j = static_cast<int>(c / g.nx);
    const int di[4] = {1, -1, 0, 0}, dj[4] = {0, 0, 1, -1};
    for (int k = 0; k < 4; ++k) {
      const int a = i + di[k], b = j + dj[k];
      if (g.Inside(a, b)) seed(a, b);
    }
  }
  int filled = 0;
  for (int64_t c = 0; c < g.size(); ++c) {
    if (!mask[c] && !outside[c]) {
      mask[c] = 1;
      ++filled;
    }
  }
  return filled;
}

// Removes corner pinches (two diagonal cells set, the other two of their 2x2 block
// empty: the boundary would touch itself at the shared corner) by setting the empty
// two; repeated until none is left. Returns the cells added.
int RemovePinches(const Grid& g, std::vector<uint8_t>& mask) {
  int added = 0;
  for (bool changed = true; changed;) {
    changed = false;
    for (int j = 0; j + 1 < g.ny; ++j) {
      for (int i = 0; i + 1 < g.nx; ++i) {
        const int64_t c00 = g.Index(i, j), c10 = g.Index(i + 1, j), c01 = g.Index(i, j + 1),
                      c11 = g.Index(i + 1, j + 1);
        const bool diag_a = mask[c00] && mask[c11] && !mask[c10] && !mask[c01];
        const bool diag_b = mask[c10] && mask[c01] && !mask[c00] && !mask[c11];
        if (diag_a || diag_b) {
          for (int64_t c : {c00, c10, c01, c11}) {
            if (!mask[c]) {
              mask[c] = 1;
              ++added;
            }
          }
          changed = true;
        }
      }
    }
  }
  return added;
}

// The state the stages of ReconstructHeightField share, filled in stage order.
struct HeightField {
  Grid g;
  int64_t i0 = 0, j0 = 0;       // grid cell (0, 0) is plane cell (i0, j0) of side cell_m
  std::vector<double> height;   // 1. per cell: measured height, NaN = unmeasured
  std::vector<uint8_t> object;  // 2. measured and above h_min
  std::vector<uint8_t> foot;    // 2. the footprint
  std::vector<double> h;        // 3. per cell: height of the footprint's cells
};

// The surface under construction (stage 4). Corner (i, j), 0 <= i <= nx, 0 <= j <= ny,
// is the lower-left corner of cell (i, j).
struct SurfaceParts {
  int cx = 0, cy = 0;                  // corners per row, rows of corners
  std::vector<int32_t> top_id;         // per corner: its top vertex, -1 = none
  std::vector<Eigen::Vector3d> vertices;
  int num_top = 0;                     // vertices [0, num_top) are the top's
  std::vector<int32_t> outline;        // top vertex ids, in loop order (footprint on the left)
  std::vector<std::array<int32_t, 3>> top_tris;
  int64_t Corner(int i, int j) const { return static_cast<int64_t>(j) * cx + i; }
};

bool FootAt(const HeightField& f, int i, int j) { return f.g.Inside(i, j) && f.foot[f.g.Index(i, j)]; }

// Sum and count of the 4-neighbours of cell (i, j) set in `mask`, their values in `h`.
int NeighbourSum(const Grid& g, const std::vector<uint8_t>& mask, const std::vector<double>& h, int i, int j,
                 double* sum) {
  int n = 0;
  const int di[4] = {1, -1, 0, 0}, dj[4] = {0, 0, 1, -1};
  for (int q = 0; q < 4; ++q) {
    const int a = i + di[q], b = j + dj[q];
    if (g.Inside(a, b) && mask[g.Index(a, b)]) {
      *sum += h[g.Index(a, b)];
      ++n;
    }
  }
  return n;
}

// --- 1. bin (a): the grid, aligned with multiples of the cell, one cell of margin beyond
// the closing radius so that the border is always empty
HeightField GridOver(const std::vector<Eigen::Matrix3Xd>& clouds_world, const HeightFieldParams& p,
                     HeightFieldStats& stats) {
  const double c = p.cell_m;
  double xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY, ymax = -INFINITY;
  for (const auto& cloud : clouds_world) {
    stats.points_in += static_cast<int>(cloud.cols());
    for (Eigen::Index k = 0; k < cloud.cols(); ++k) {
      const Eigen::Vector3d q = cloud.col(k);
      if (!q.allFinite() || q.z() > p.max_height_m) continue;
      ++stats.points_used;
      xmin = std::min(xmin, q.x());
      xmax = std::max(xmax, q.x());
      ymin = std::min(ymin, q.y());
      ymax = std::max(ymax, q.y());
    }
  }
  if (stats.points_used == 0)
    throw std::runtime_error("height field: no finite point at most " + Num(p.max_height_m * 1e3) +
                             " mm above the table in " + std::to_string(clouds_world.size()) + " cloud(s) (" +
                             std::to_string(stats.points_in) + " points)");
  const int margin = p.closing_cells + 2;
  HeightField f;
  Grid& g = f.g;
  g.cell = c;
  f.i0 = static_cast<int64_t>(std::floor(xmin / c)) - margin;
  f.j0 = static_cast<int64_t>(std::floor(ymin / c)) - margin;
  const int64_t nx = static_cast<int64_t>(std::floor(xmax / c)) + margin + 1 - f.i0;
  const int64_t ny = static_cast<int64_t>(std::floor(ymax / c)) + margin + 1 - f.j0;
  if (nx * ny > p.max_cells)
    throw std::runtime_error("height field: the points span " + Num(1e3 * (xmax - xmin)) + " x " +
                             Num(1e3 * (ymax - ymin)) + " mm, " + std::to_string(nx * ny) + " cells of " +
                             Num(c * 1e3) + " mm, expected at most " + std::to_string(p.max_cells) +
                             " (stray points far from the object?)");
  g.nx = static_cast<int>(nx);
  g.ny = static_cast<int>(ny);
  g.x0 = static_cast<double>(f.i0) * c;
  g.y0 = static_cast<double>(f.j0) * c;
  stats.grid_nx = g.nx;
  stats.grid_ny = g.ny;
  return f;
}

// --- 1. bin (b): each cell's height, the height_quantile quantile of its points' z
void BinHeights(const std::vector<Eigen::Matrix3Xd>& clouds_world, const HeightFieldParams& p, HeightField& f,
                HeightFieldStats& stats) {
  const double c = p.cell_m;
  // (cell, z) pairs sorted: each cell's z values contiguous and in order
  std::vector<std::pair<int64_t, double>> binned;
  binned.reserve(static_cast<size_t>(stats.points_used));
  for (const auto& cloud : clouds_world) {
    for (Eigen::Index k = 0; k < cloud.cols(); ++k) {
      const Eigen::Vector3d q = cloud.col(k);
      if (!q.allFinite() || q.z() > p.max_height_m) continue;
      const int i = static_cast<int>(static_cast<int64_t>(std::floor(q.x() / c)) - f.i0);
      const int j = static_cast<int>(static_cast<int64_t>(std::floor(q.y() / c)) - f.j0);
      binned.emplace_back(f.g.Index(i, j), q.z());
    }
  }
  std::sort(binned.begin(), binned.end());
  f.height.assign(static_cast<size_t>(f.g.size()), NAN);  // NaN = unmeasured
  for (size_t a = 0; a < binned.size();) {
    size_t b = a;
    while (b < binned.size() && binned[b].first == binned[a].first) ++b;
    const size_t n = b - a;
    if (static_cast<int>(n) >= p.min_points_per_cell) {
      // linear interpolation between order statistics
      const double r = p.height_quantile * static_cast<double>(n - 1);
      const size_t lo = static_cast<size_t>(std::floor(r));
      const size_t hi = std::min(lo + 1, n - 1);
      const double fr = r - static_cast<double>(lo);
      f.height[binned[a].first] = (1.0 - fr) * binned[a + lo].second + fr * binned[a + hi].second;
      ++stats.cells_measured;
    }
    a = b;
  }
}

// --- 2. footprint
void Footprint(const HeightFieldParams& p, HeightField& f, HeightFieldStats& stats) {
  const Grid& g = f.g;
  const double c = p.cell_m;
  f.object.assign(static_cast<size_t>(g.size()), 0);
  for (int64_t k = 0; k < g.size(); ++k) {
    f.object[k] = std::isfinite(f.height[k]) && f.height[k] > p.min_height_m;
    stats.cells_object += f.object[k];
  }
  if (stats.cells_object == 0)
    throw std::runtime_error("height field: no object in the clouds (no cell of " + Num(c * 1e3) +
                             " mm with at least " + std::to_string(p.min_points_per_cell) + " points higher than " +
                             Num(p.min_height_m * 1e3) + " mm; " + std::to_string(stats.points_used) + " points)");
  std::vector<uint8_t> foot = LargestComponent(g, f.object);
  int kept = 0;
  for (uint8_t v : foot) kept += v;
  stats.cells_dropped = stats.cells_object - kept;
  if (p.closing_cells > 0) foot = Morph(g, Morph(g, foot, p.closing_cells, true), p.closing_cells, false);
  if (p.opening_cells > 0) {
    foot = Morph(g, Morph(g, foot, p.opening_cells, false), p.opening_cells, true);
    foot = LargestComponent(g, foot);  // (opening can split off a thin part)
    bool any = false;
    for (uint8_t v : foot) any = any || v;
    if (!any)
      throw std::runtime_error("height field: the object's footprint is thinner than " +
                               std::to_string(2 * p.opening_cells + 1) + " cells of " + Num(c * 1e3) +
                               " mm everywhere (" + std::to_string(kept) + " cells before the opening)");
  }
  FillHoles(g, foot);
  RemovePinches(g, foot);
  FillHoles(g, foot);  // (pinch removal can enclose a cell)
  for (int64_t k = 0; k < g.size(); ++k) {
    stats.cells_footprint += foot[k];
    if (foot[k] && !f.object[k]) ++stats.cells_added;
    if (!foot[k] && f.object[k]) ++stats.cells_removed;
  }
  f.foot = std::move(foot);
}

// --- 3. heights (a): harmonic fill of the footprint's unknown cells
void FillHeights(HeightField& f) {
  const Grid& g = f.g;
  std::vector<uint8_t> known(static_cast<size_t>(g.size()), 0);
  f.h.assign(static_cast<size_t>(g.size()), 0.0);
  for (int64_t k = 0; k < g.size(); ++k) {
    if (f.foot[k] && f.object[k]) {
      known[k] = 1;
      f.h[k] = f.height[k];
    }
  }
  // initial guess in rings around the known cells (mean of assigned 4-neighbours)
  std::vector<uint8_t> assigned = known;
  for (bool progress = true; progress;) {
    progress = false;
    std::vector<std::pair<int64_t, double>> ring;
    for (int j = 0; j < g.ny; ++j) {
      for (int i = 0; i < g.nx; ++i) {
        const int64_t k = g.Index(i, j);
        if (!f.foot[k] || assigned[k]) continue;
        double sum = 0;
        const int n = NeighbourSum(g, assigned, f.h, i, j, &sum);
        if (n > 0) ring.emplace_back(k, sum / n);
      }
    }
    for (const auto& [k, v] : ring) {
      f.h[k] = v;
      assigned[k] = 1;
      progress = true;
    }
  }
  // Gauss-Seidel on the Laplace equation over the unknown cells (known ones fixed)
  for (int it = 0; it < 200; ++it) {
    for (int j = 0; j < g.ny; ++j) {
      for (int i = 0; i < g.nx; ++i) {
        const int64_t k = g.Index(i, j);
        if (!f.foot[k] || known[k]) continue;
        double sum = 0;
        const int n = NeighbourSum(g, f.foot, f.h, i, j, &sum);
        if (n > 0) f.h[k] = sum / n;
      }
    }
  }
}

// --- 3. heights (b): smooth_iterations passes of the 3x3 binomial kernel over the footprint
void SmoothHeights(const HeightFieldParams& p, HeightField& f) {
  const Grid& g = f.g;
  for (int it = 0; it < p.smooth_iterations; ++it) {
    std::vector<double> smoothed = f.h;
    for (int j = 0; j < g.ny; ++j) {
      for (int i = 0; i < g.nx; ++i) {
        const int64_t k = g.Index(i, j);
        if (!f.foot[k]) continue;
        double sum = 0, weight = 0;
        for (int b = -1; b <= 1; ++b) {
          for (int a = -1; a <= 1; ++a) {
            if (!g.Inside(i + a, j + b) || !f.foot[g.Index(i + a, j + b)]) continue;
            const double w = (a == 0 ? 2.0 : 1.0) * (b == 0 ? 2.0 : 1.0);
            sum += w * f.h[g.Index(i + a, j + b)];
            weight += w;
          }
        }
        smoothed[k] = sum / weight;
      }
    }
    f.h.swap(smoothed);
  }
}

// --- 4. surface (a): the top vertices, one per corner of a footprint cell at the mean
// height of its footprint cells
SurfaceParts TopVertices(const HeightFieldParams& p, const HeightField& f) {
  const Grid& g = f.g;
  const double c = p.cell_m;
  SurfaceParts s;
  s.cx = g.nx + 1;
  s.cy = g.ny + 1;
  const double min_top = std::max(0.5 * p.min_height_m, 0.1 * c);  // [m] walls never degenerate
  s.top_id.assign(static_cast<size_t>(s.cx) * s.cy, -1);
  for (int j = 0; j < s.cy; ++j) {
    for (int i = 0; i < s.cx; ++i) {
      double sum = 0;
      int n = 0;
      for (int b = j - 1; b <= j; ++b) {
        for (int a = i - 1; a <= i; ++a) {
          if (FootAt(f, a, b)) {
            sum += f.h[g.Index(a, b)];
            ++n;
          }
        }
      }
      if (n == 0) continue;
      s.top_id[s.Corner(i, j)] = static_cast<int32_t>(s.vertices.size());
      s.vertices.emplace_back(g.x0 + i * c, g.y0 + j * c, std::max(sum / n, min_top));
    }
  }
  s.num_top = static_cast<int>(s.vertices.size());
  return s;
}

// --- 4. surface (b): the outline, boundary edges of footprint cells, counter-clockwise
// around each cell (the footprint on the left), chained into one loop; after pinch
// removal each boundary corner starts exactly one of them
void TraceOutline(const HeightField& f, SurfaceParts& s, HeightFieldStats& stats) {
  const Grid& g = f.g;
  std::vector<int32_t> next_corner(static_cast<size_t>(s.cx) * s.cy, -1);
  int boundary_edges = 0;
  auto add_edge = [&](int64_t from, int64_t to) {
    if (next_corner[from] >= 0)
      throw std::runtime_error("height field: the footprint's outline touches itself (internal error)");
    next_corner[from] = static_cast<int32_t>(to);
    ++boundary_edges;
  };
  for (int j = 0; j < g.ny; ++j) {
    for (int i = 0; i < g.nx; ++i) {
      if (!FootAt(f, i, j)) continue;
      if (!FootAt(f, i, j - 1)) add_edge(s.Corner(i, j), s.Corner(i + 1, j));
      if (!FootAt(f, i + 1, j)) add_edge(s.Corner(i + 1, j), s.Corner(i + 1, j + 1));
      if (!FootAt(f, i, j + 1)) add_edge(s.Corner(i + 1, j + 1), s.Corner(i, j + 1));
      if (!FootAt(f, i - 1, j)) add_edge(s.Corner(i, j + 1), s.Corner(i, j));
    }
  }
  int64_t start = -1;
  for (int64_t k = 0; k < static_cast<int64_t>(next_corner.size()) && start < 0; ++k)
    if (next_corner[k] >= 0) start = k;
  for (int64_t k = start;;) {
    s.outline.push_back(s.top_id[k]);
    k = next_corner[k];
    if (k == start) break;
    if (static_cast<int>(s.outline.size()) > boundary_edges)
      throw std::runtime_error("height field: the footprint's outline does not close (internal error)");
  }
  if (static_cast<int>(s.outline.size()) != boundary_edges)
    throw std::runtime_error("height field: the footprint's outline has " + std::to_string(boundary_edges) +
                             " edges, but its loop only " + std::to_string(s.outline.size()) + " (internal error)");
  stats.outline_vertices = static_cast<int>(s.outline.size());
}

// --- 4. surface (c): top triangles, counter-clockwise in xy (normal up)
void TopTriangles(const HeightField& f, SurfaceParts& s) {
  const Grid& g = f.g;
  for (int j = 0; j < g.ny; ++j) {
    for (int i = 0; i < g.nx; ++i) {
      if (!FootAt(f, i, j)) continue;
      const int32_t a = s.top_id[s.Corner(i, j)], b = s.top_id[s.Corner(i + 1, j)],
                    d = s.top_id[s.Corner(i + 1, j + 1)], e = s.top_id[s.Corner(i, j + 1)];
      // the diagonal: through the corner between two boundary sides of the cell (the
      // outline's smoothing moves that corner toward the cell's inside; the other
      // diagonal would make a triangle of three outline vertices that it flattens),
      // else alternating
      const bool out_b = !FootAt(f, i, j - 1), out_r = !FootAt(f, i + 1, j), out_t = !FootAt(f, i, j + 1),
                 out_l = !FootAt(f, i - 1, j);
      bool even = (i + j) % 2 == 0;  // diagonal c00-c11
      if (out_l + out_r + out_b + out_t == 2) {
        if ((out_l && out_b) || (out_r && out_t)) even = true;
        if ((out_b && out_r) || (out_t && out_l)) even = false;
      }
      if (even) {
        s.top_tris.push_back({a, b, d});
        s.top_tris.push_back({a, d, e});
      } else {
        s.top_tris.push_back({a, b, e});
        s.top_tris.push_back({b, d, e});
      }
    }
  }
}

// Moves the outline's top vertices from their grid positions `grid_xy`: `iterations`
// Taubin passes in xy, then `inset` along the inward normal.
void PlaceOutline(const std::vector<Eigen::Vector2d>& grid_xy, int iterations, double inset, SurfaceParts& s) {
  const int m = static_cast<int>(s.outline.size());
  std::vector<Eigen::Vector2d> xy = grid_xy, moved(static_cast<size_t>(m));
  for (int it = 0; it < iterations; ++it) {
    for (const double factor : {0.5, -0.53}) {
      for (int k = 0; k < m; ++k) {
        const Eigen::Vector2d& prev = xy[(k + m - 1) % m];
        const Eigen::Vector2d& next = xy[(k + 1) % m];
        moved[k] = xy[k] + factor * (0.5 * (prev + next) - xy[k]);
      }
      xy.swap(moved);
    }
  }
  for (int k = 0; k < m; ++k) {
    // the footprint is on the left of prev -> next: the inward normal is the tangent turned +90 deg
    const Eigen::Vector2d tangent = (xy[(k + 1) % m] - xy[(k + m - 1) % m]).normalized();
    moved[k] = xy[k] + inset * Eigen::Vector2d(-tangent.y(), tangent.x());
  }
  for (int k = 0; k < m; ++k) s.vertices[s.outline[k]].head<2>() = moved[k];
}

// The first top triangle that lost its counter-clockwise turn (with a margin), or null.
const std::array<int32_t, 3>* FoldedTriangle(const SurfaceParts& s, double c) {
  for (const auto& t : s.top_tris) {
    const Eigen::Vector2d p0 = s.vertices[t[0]].head<2>(), p1 = s.vertices[t[1]].head<2>(),
                          p2 = s.vertices[t[2]].head<2>();
    const double twice = (p1 - p0).x() * (p2 - p0).y() - (p1 - p0).y() * (p2 - p0).x();
    if (!(twice > 0.05 * c * c)) return &t;
  }
  return nullptr;
}

// --- 4. surface (d): the outline in xy: Taubin smoothing, then the inset along the
// inward normal; if that folds a top triangle over, fewer smoothing passes, and at last
// no inset
void SmoothOutline(const HeightFieldParams& p, SurfaceParts& s, HeightFieldStats& stats) {
  const double c = p.cell_m;
  const int m = static_cast<int>(s.outline.size());
  std::vector<Eigen::Vector2d> grid_xy(static_cast<size_t>(m));
  for (int k = 0; k < m; ++k) grid_xy[k] = s.vertices[s.outline[k]].head<2>();
  int iterations = p.boundary_smooth_iterations;
  double inset = p.outline_inset_cells * c;
  for (;;) {
    PlaceOutline(grid_xy, iterations, inset, s);
    if (!FoldedTriangle(s, c)) break;
    if (iterations > 0) {
      iterations /= 2;
    } else if (inset > 0) {
      iterations = p.boundary_smooth_iterations;
      inset = 0;
    } else {
      const Eigen::Vector3d& q = s.vertices[(*FoldedTriangle(s, c))[0]];
      throw std::runtime_error("height field: a top triangle near (" + Num(1e3 * q.x()) + ", " + Num(1e3 * q.y()) +
                               ") mm is degenerate (internal error)");
    }
  }
  stats.outline_smooth_iterations = iterations;
  stats.outline_inset_m = inset;
}

// --- 4. surface (e): the bottom (the top flattened onto z = 0, reversed) and the walls
// (rows of vertices below each outline vertex, row r at r / rows of its height)
ClosedSurface CloseSurface(const HeightFieldParams& p, SurfaceParts& s, HeightFieldStats& stats) {
  std::vector<Eigen::Vector3d>& vertices = s.vertices;
  const std::vector<int32_t>& outline = s.outline;
  const int m = static_cast<int>(outline.size());
  double outline_height = 0;
  for (int k = 0; k < m; ++k) outline_height += vertices[outline[k]].z();
  outline_height /= m;
  const int rows =
      p.wall_rows > 0 ? p.wall_rows : std::max(1, static_cast<int>(std::lround(outline_height / p.cell_m)));
  stats.wall_rows = rows;
  // bottom vertex ids: one per top vertex
  std::vector<int32_t> bottom_of(static_cast<size_t>(s.num_top));
  for (int v = 0; v < s.num_top; ++v) {
    bottom_of[v] = static_cast<int32_t>(vertices.size());
    vertices.emplace_back(vertices[v].x(), vertices[v].y(), 0.0);
  }
  // wall vertex of outline vertex k at row r (0 = bottom, rows = top)
  std::vector<int32_t> wall(static_cast<size_t>(m) * (rows + 1));
  auto wall_at = [&](int k, int r) -> int32_t& { return wall[static_cast<size_t>(k) * (rows + 1) + r]; };
  for (int k = 0; k < m; ++k) {
    const Eigen::Vector3d top = vertices[outline[k]];
    wall_at(k, 0) = bottom_of[outline[k]];
    for (int r = 1; r < rows; ++r) {
      wall_at(k, r) = static_cast<int32_t>(vertices.size());
      vertices.emplace_back(top.x(), top.y(), top.z() * r / rows);
    }
    wall_at(k, rows) = outline[k];
  }
  ClosedSurface surface;
  std::vector<std::array<int32_t, 3>>& tris = surface.triangles;
  double footprint_area = 0;
  for (const auto& t : s.top_tris) {
    tris.push_back(t);
    tris.push_back({bottom_of[t[0]], bottom_of[t[2]], bottom_of[t[1]]});  // reversed: normal down
    const Eigen::Vector2d p0 = vertices[t[0]].head<2>(), p1 = vertices[t[1]].head<2>(), p2 = vertices[t[2]].head<2>();
    footprint_area += 0.5 * ((p1 - p0).x() * (p2 - p0).y() - (p1 - p0).y() * (p2 - p0).x());
  }
  for (int k = 0; k < m; ++k) {
    const int l = (k + 1) % m;
    for (int r = 0; r < rows; ++r) {
      // the footprint on the left of k -> l: outward is to the right
      tris.push_back({wall_at(k, r), wall_at(l, r), wall_at(l, r + 1)});
      tris.push_back({wall_at(k, r), wall_at(l, r + 1), wall_at(k, r + 1)});
    }
  }
  surface.vertices.resize(3, static_cast<Eigen::Index>(vertices.size()));
  for (size_t v = 0; v < vertices.size(); ++v) surface.vertices.col(static_cast<Eigen::Index>(v)) = vertices[v];
  stats.footprint_area_m2 = footprint_area;
  return surface;
}

}  // namespace


void ValidateHeightFieldParams(const HeightFieldParams& p) {
  std::string errors;
  auto check = [&](bool ok, const std::string& name, const std::string& expected, double got) {
    if (!ok) errors += "\n  " + name + ": expected " + expected + ", got " + Num(got);
  };
  check(std::isfinite(p.cell_m) && p.cell_m >= 2e-4 && p.cell_m <= 0.05, "cell_m", "[0.0002, 0.05] m", p.cell_m);
  check(p.height_quantile >= 0 && p.height_quantile <= 1, "height_quantile", "[0, 1]", p.height_quantile);
  check(p.min_points_per_cell >= 1, "min_points_per_cell", ">= 1", p.min_points_per_cell);
  check(std::isfinite(p.min_height_m) && p.min_height_m >= 0, "min_height_m", ">= 0 m", p.min_height_m);
  check(std::isfinite(p.max_height_m) && p.max_height_m > p.min_height_m, "max_height_m", "> min_height_m",
        p.max_height_m);
  check(p.closing_cells >= 0 && p.closing_cells <= 10, "closing_cells", "[0, 10]", p.closing_cells);
  check(p.opening_cells >= 0 && p.opening_cells <= 10, "opening_cells", "[0, 10]", p.opening_cells);
  check(p.smooth_iterations >= 0 && p.smooth_iterations <= 100, "smooth_iterations", "[0, 100]", p.smooth_iterations);
  check(p.boundary_smooth_iterations >= 0 && p.boundary_smooth_iterations <= 1000, "boundary_smooth_iterations",
        "[0, 1000]", p.boundary_smooth_iterations);
  check(std::isfinite(p.outline_inset_cells) && p.outline_inset_cells >= 0 && p.outline_inset_cells <= 2,
        "outline_inset_cells", "[0, 2]", p.outline_inset_cells);
  check(p.wall_rows >= 0 && p.wall_rows <= 1000, "wall_rows", "[0, 1000] (0 = automatic)", p.wall_rows);
  check(p.max_cells >= 1, "max_cells", ">= 1", p.max_cells);
  if (!errors.empty()) throw std::invalid_argument("height-field parameters out of range:" + errors);
}

ClosedSurface ReconstructHeightField(const std::vector<Eigen::Matrix3Xd>& clouds_world,
                                     const HeightFieldParams& p, HeightFieldStats* stats_out) {
  ValidateHeightFieldParams(p);
  HeightFieldStats stats;
  HeightField field = GridOver(clouds_world, p, stats);  // 1. bin
  BinHeights(clouds_world, p, field, stats);
  Footprint(p, field, stats);                                // 2. footprint
  FillHeights(field);                                        // 3. heights
  SmoothHeights(p, field);
  SurfaceParts parts = TopVertices(p, field);                // 4. surface
  TraceOutline(field, parts, stats);
  TopTriangles(field, parts);
  SmoothOutline(p, parts, stats);
  ClosedSurface surface = CloseSurface(p, parts, stats);
  stats.max_height_m = surface.vertices.row(2).maxCoeff();
  stats.volume_m3 = ClosedSurfaceVolume(surface);
  if (stats_out) *stats_out = stats;
  return surface;
}

}  // namespace softservo
