// The coarse volumetric model from RGB-D scans of an object lying on the table (paper
// IV-B, first paragraph; docs/commands.md#scan): object point clouds (world frame, table top
// z = 0) from one or more views -> a closed surface closed by the table plane. Meshing
// the surface into tetrahedra is GenerateMeshFromSurface (io/gmsh_io.h).
//
// Method: a 2.5-D height field over the table. An object resting on a table and seen
// from above is, to the camera, a height function z = H(x, y) over its footprint: the
// part lying on the table is never seen (the paper closes it with the table plane), and
// the sides are steep but not undercut for the convex, dome-like objects of the paper.
// Reconstructing H on a grid is robust where general surface reconstruction (Poisson,
// greedy projection) is fragile: it merges any number of views by binning, needs no
// normals, tolerates depth noise and missing pixels by robust per-cell statistics, and
// gives a closed 2-manifold by construction.
//   1. bin     every point above max_height_m is dropped; the others fall into square
//              cells of cell_m over the table (grid aligned with multiples of cell_m, so
//              the result does not depend on the bounding box). A cell with at least
//              min_points_per_cell points has height = the height_quantile quantile of
//              their z (0.5: the median, which on a sloped cell is the height at the
//              cell's centre, the volume-preserving value; robust to noise and to the
//              few mixed pixels at depth edges).
//   2. foot-   cells higher than min_height_m (h_min; perception already cuts what is
//      print   below its own h_min, so the table itself leaves the cells empty); the
//              largest 4-connected component (the depth noise tail above the far table
//              makes small islands); a morphological closing of closing_cells (gaps
//              between views, a notch of missing pixels), then an opening of
//              opening_cells (with 1: every cell then lies in a full 3x3 block, so no
//              cell has two opposite or three sides on the outline - spurs and
//              one-cell corridors, which the outline's smoothing would fold); every
//              hole not connected to the grid's border filled (the object sits on the table: what is enclosed
//              and unseen is object); corner pinches (two cells touching only at a
//              corner, a non-manifold vertex) removed by adding the two other cells.
//   3. heights cells of the footprint without a measured height (filled, closed) get the
//              harmonic interpolation of their neighbours (Gauss-Seidel, fixed order);
//              then smooth_iterations passes of the 3x3 binomial kernel over footprint
//              cells only.
//   4. surface vertices at cell corners. Top: corner height = mean of its footprint
//              cells, two triangles per footprint cell (diagonals alternating, except
//              in a cell with two outline sides: through their shared corner).
//              Outline: the footprint's boundary edges chained into one loop with the
//              footprint on its left, the staircase smoothed in xy by
//              boundary_smooth_iterations Taubin passes (lambda 0.5, mu -0.53: smooths
//              without shrinking), then moved inward by outline_inset_cells (a cell
//              that the rim crosses is in the footprint whole: the staircase is on
//              average half a cell too far out). Should either fold a top triangle
//              over, the smoothing passes are halved, and at last the inset dropped.
//              Walls: vertical strips from each outline vertex's top height down to
//              z = 0, wall_rows rows. Bottom: the top's triangulation
//              flattened onto z = 0, reversed. All normals outward.
// Deterministic: fixed iteration orders, sorts with total orders, no threads.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "core/mesh/closed_surface.h"

namespace softservo {

struct HeightFieldParams {
  double cell_m = 0.0025;              // [m] grid cell side, in [0.2 mm, 50 mm]
  double height_quantile = 0.5;        // quantile of a cell's z values taken as its height, in [0, 1]
  int min_points_per_cell = 3;         // cells with fewer points are unmeasured (>= 1)
  double min_height_m = 0.005;         // [m] h_min: cells at or below are not object (>= 0)
  double max_height_m = 1.0;           // [m] points higher are ignored (> min_height_m)
  int closing_cells = 1;               // [cells] radius of the footprint's closing, in [0, 10]
  int opening_cells = 1;               // [cells] radius of its opening (after the closing), in [0, 10]
  int smooth_iterations = 1;           // 3x3 binomial passes on the heights, in [0, 100]
  int boundary_smooth_iterations = 10;  // Taubin passes on the outline (xy), in [0, 1000]
  double outline_inset_cells = 0.5;    // [cells] outline moved inward by this, in [0, 2]: a cell the
                                       // object's rim crosses counts whole, half a cell too far out
                                       // on average
  int wall_rows = 0;                   // rows of the walls; 0 = mean outline height / cell_m, at least 1
  int max_cells = 16000000;            // grid size limit (a stray far point would blow it up)
};

// Throws std::invalid_argument listing every field out of range (name, expected, got).
void ValidateHeightFieldParams(const HeightFieldParams& params);

struct HeightFieldStats {
  int points_in = 0;            // points given (all clouds)
  int points_used = 0;          // finite, at most max_height_m
  int grid_nx = 0, grid_ny = 0; // [cells]
  int cells_measured = 0;       // cells with a height (>= min_points_per_cell points)
  int cells_object = 0;         // measured cells above h_min
  int cells_dropped = 0;        // object cells outside the largest component
  int cells_added = 0;          // footprint cells added by closing, hole filling, pinch removal
  int cells_removed = 0;        // object cells of the largest component removed by the opening
  int cells_footprint = 0;      // final footprint
  int outline_vertices = 0;     // vertices of the outline loop
  int wall_rows = 0;
  int outline_smooth_iterations = 0;  // Taubin passes applied (fewer than asked if more folded a triangle)
  double outline_inset_m = 0;         // [m] inset applied (0 if it folded a triangle)
  double footprint_area_m2 = 0; // [m^2] inside the smoothed outline (bottom face)
  double max_height_m = 0;      // [m] highest top vertex
  double volume_m3 = 0;         // [m^3] enclosed by the closed surface
};

// Steps 1-4 above on clouds_world (each 3 x n, world frame, metres; views merged).
// Throws std::invalid_argument for bad parameters, std::runtime_error when no cell
// rises above h_min ("no object in the clouds") or the points span too many cells.
ClosedSurface ReconstructHeightField(const std::vector<Eigen::Matrix3Xd>& clouds_world,
                                     const HeightFieldParams& params = {}, HeightFieldStats* stats = nullptr);

}  // namespace softservo
