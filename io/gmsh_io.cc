#include "io/gmsh_io.h"

#include <gmsh.h>
#include <Eigen/Geometry>
#include <sys/resource.h>
#include <sys/statvfs.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <functional>
#include <fstream>
#include <iterator>
#include <mutex>
#include <numbers>
#include <optional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "io/atomic_file.h"
#include "io/digest.h"

namespace softservo::io {
namespace {

namespace fs = std::filesystem;

constexpr int kGmshTet4 = 4;           // MSH element type: 4-node tetrahedron
constexpr double kAimTolerance = 0.015;  // stop searching inside +-1.5%
constexpr double kAcceptTolerance = 0.03;  // requirement: +-3%
constexpr int kMaxMeshingAttempts = 12;
constexpr int kMinTargetNodes = 50;
constexpr int kMaxTargetNodes = 5000000;

std::string Fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), format, v);
  return buf;
}

// Gmsh keeps global state: one mutex for every call, initialised once per process.
std::mutex& GmshMutex() {
  static std::mutex mutex;
  return mutex;
}
bool gmsh_initialized = false;   // guarded by GmshMutex()
bool gmsh_needs_restart = false;  // guarded by GmshMutex()

// Holds the Gmsh lock for its lifetime and leaves Gmsh with an empty model.
class GmshSession {
 public:
  GmshSession() : lock_(GmshMutex()) {
    if (gmsh_initialized && gmsh_needs_restart) {
      // An exception escaped from inside Gmsh, which can leave its global "busy" lock
      // set (later calls then silently do nothing): start again from a clean state.
      try {
        gmsh::finalize();
      } catch (...) {
      }
      gmsh_initialized = false;
    }
    gmsh_needs_restart = false;
    if (!gmsh_initialized) {
      // No argv, no gmshrc/gmsh-options: the result must not depend on user files.
      gmsh::initialize(0, nullptr, /*readConfigFiles=*/false);
      gmsh_initialized = true;
    }
    gmsh::option::setNumber("General.Terminal", 0);
    // Errors are detected from the log (Check), not from exceptions: an exception thrown
    // through Gmsh's internals leaves it locked. 0 = neither throw nor exit.
    gmsh::option::setNumber("General.AbortOnError", 0);
    gmsh::option::setNumber("General.NumThreads", 1);
    gmsh::option::setNumber("Mesh.RandomSeed", 1);
    gmsh::clear();
    gmsh::logger::start();
  }
  ~GmshSession() {
    try {
      gmsh::logger::stop();
      gmsh::clear();
    } catch (...) {
    }
  }
  GmshSession(const GmshSession&) = delete;
  GmshSession& operator=(const GmshSession&) = delete;

  // Logged lines since the last call, filtered to warnings and errors. Gmsh's "I'm
  // busy" (its global lock is stuck) is reported as an error.
  std::vector<std::string> TakeProblems() {
    std::vector<std::string> lines, problems;
    gmsh::logger::get(lines);
    for (size_t i = consumed_; i < lines.size(); ++i) {
      if (lines[i].rfind("Warning", 0) == 0 || lines[i].rfind("Error", 0) == 0) {
        problems.push_back(lines[i]);
      } else if (lines[i].find("I'm busy") != std::string::npos) {
        problems.push_back("Error: Gmsh is locked (" + lines[i] + ")");
        gmsh_needs_restart = true;
      }
    }
    consumed_ = lines.size();
    return problems;
  }

  // Throws std::runtime_error "<context>: Gmsh Error: ..." if Gmsh logged an error since
  // the last TakeProblems/Check; warnings are appended to `warnings` if given.
  void Check(const std::string& context, std::vector<std::string>* warnings = nullptr) {
    std::string first_error;
    for (const auto& line : TakeProblems()) {
      if (line.rfind("Error", 0) == 0) {
        if (first_error.empty()) first_error = line;
      } else if (warnings) {
        warnings->push_back(line);
      }
    }
    if (!first_error.empty()) throw std::runtime_error(context + ": Gmsh " + first_error);
  }

 private:
  std::lock_guard<std::mutex> lock_;
  size_t consumed_ = 0;
};

// Runs `body` and turns what Gmsh throws (std::string in 4.8; anything that is not a
// std::exception) into a std::runtime_error prefixed with `context`. std::exceptions
// (ours, already carrying context) pass through unchanged.
template <typename F>
auto CallGmsh(const std::string& context, F&& body) -> decltype(body()) {
  std::string what;
  try {
    return body();
  } catch (const std::exception&) {
    throw;
  } catch (const std::string& e) {
    what = e;
  } catch (const char* e) {
    what = e;
  } catch (...) {
    what = "";
  }
  gmsh_needs_restart = true;
  if (what.empty()) {
    std::string last;
    try {
      gmsh::logger::getLastError(last);
    } catch (...) {
    }
    what = last.empty() ? "unknown error" : last;
  }
  throw std::runtime_error(context + ": Gmsh error: " + what);
}

// Reads the current Gmsh model's 4-node tets into a validated TetMesh.
TetMesh ExtractTetMesh(const std::string& context) {
  std::vector<std::size_t> element_tags, element_nodes;
  gmsh::model::mesh::getElementsByType(kGmshTet4, element_tags, element_nodes);
  if (element_tags.empty()) {
    std::vector<int> types;
    gmsh::model::mesh::getElementTypes(types);
    std::string found;
    for (int t : types) {
      std::string name;
      int dim = 0, order = 0, num_nodes = 0, num_primary = 0;
      std::vector<double> local;
      gmsh::model::mesh::getElementProperties(t, name, dim, order, num_nodes, local, num_primary);
      found += (found.empty() ? "" : ", ") + name + " (type " + std::to_string(t) + ")";
    }
    throw std::runtime_error(context + ": no 4-node tetrahedra (Gmsh element type 4), found " +
                             (found.empty() ? std::string("no elements") : found));
  }
  if (element_nodes.size() != 4 * element_tags.size())
    throw std::runtime_error(context + ": inconsistent tet connectivity from Gmsh");

  std::vector<std::size_t> node_tags;
  std::vector<double> coords, parametric;
  gmsh::model::mesh::getNodes(node_tags, coords, parametric, -1, -1, false, false);
  // Position of each node tag in `coords`, sorted by tag for lookup.
  std::vector<std::pair<std::size_t, std::size_t>> tag_pos(node_tags.size());
  for (size_t i = 0; i < node_tags.size(); ++i) tag_pos[i] = {node_tags[i], i};
  std::sort(tag_pos.begin(), tag_pos.end());
  // Used node tags, in increasing order -> compact indices.
  std::vector<std::size_t> used(element_nodes);
  std::sort(used.begin(), used.end());
  used.erase(std::unique(used.begin(), used.end()), used.end());
  Eigen::Matrix3Xd nodes(3, static_cast<Eigen::Index>(used.size()));
  for (size_t i = 0; i < used.size(); ++i) {
    auto it = std::lower_bound(tag_pos.begin(), tag_pos.end(), std::make_pair(used[i], std::size_t{0}));
    if (it == tag_pos.end() || it->first != used[i])
      throw std::runtime_error(context + ": a tet references node tag " + std::to_string(used[i]) +
                               ", which has no coordinates");
    for (int d = 0; d < 3; ++d) nodes(d, static_cast<Eigen::Index>(i)) = coords[3 * it->second + d];
  }
  auto index_of = [&](std::size_t tag) {
    return static_cast<int32_t>(std::lower_bound(used.begin(), used.end(), tag) - used.begin());
  };
  // Tets in increasing element tag order.
  std::vector<size_t> order(element_tags.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return element_tags[a] < element_tags[b]; });
  std::vector<std::array<int32_t, 4>> tets(element_tags.size());
  for (size_t t = 0; t < order.size(); ++t)
    for (int k = 0; k < 4; ++k) tets[t][k] = index_of(element_nodes[4 * order[t] + k]);
  try {
    return BuildTetMesh(std::move(nodes), std::move(tets));
  } catch (const MeshError& e) {
    throw MeshError(context + ": " + e.what());
  }
}

std::string CountText(double v) { return Fmt("%.10g", v); }

// Mesh size limits: at least 3 nodes through the thinnest extent.
double ThinnestExtent(const ShapeSpec& spec) {
  const Eigen::Vector3d& s = spec.size;
  if (spec.shape == "half-ellipsoid") return std::min({2.0 * s[0], 2.0 * s[1], s[2]});
  return s.minCoeff();
}

// Surface area [m^2]; the ellipsoid part uses Knud Thomsen's formula (about 1%).
double ShapeSurfaceArea(const ShapeSpec& spec) {
  const double a = spec.size[0], b = spec.size[1], c = spec.size[2];
  if (spec.shape == "half-ellipsoid") {
    const double p = 1.6075;
    const double mean = (std::pow(a * b, p) + std::pow(a * c, p) + std::pow(b * c, p)) / 3.0;
    return 2.0 * std::numbers::pi * std::pow(mean, 1.0 / p) + std::numbers::pi * a * b;
  }
  return 2.0 * (a * b + a * c + b * c);
}

// Node count model of Gmsh's uniform-size Delaunay mesh, fitted on the half-ellipsoid
// (2000..20000 nodes, within ~3% there and for the slab): N(h) = 0.685 V/h^3 + 0.867 S/h^2.
struct NodeCountModel {
  double volume_term, surface_term;
  double Nodes(double h) const { return volume_term / (h * h * h) + surface_term / (h * h); }
  // d log N / d log h
  double Slope(double h) const {
    const double v = volume_term / (h * h * h), s = surface_term / (h * h);
    return -(3.0 * v + 2.0 * s) / (v + s);
  }
  double SizeFor(double nodes) const {  // N(h) is decreasing: bisection on log h
    double lo = std::log(1e-9), hi = std::log(1e3);
    for (int i = 0; i < 200; ++i) {
      const double mid = 0.5 * (lo + hi);
      (Nodes(std::exp(mid)) > nodes ? lo : hi) = mid;
    }
    return std::exp(0.5 * (lo + hi));
  }
};

std::string SpecText(const ShapeSpec& spec) {
  return spec.shape + " " + CountText(spec.size[0] * 1e3) + "x" + CountText(spec.size[1] * 1e3) + "x" +
         CountText(spec.size[2] * 1e3) + " mm";
}

// Builds the OCC geometry of the spec in the current (empty) model.
void BuildGeometry(const ShapeSpec& spec) {
  const double a = spec.size[0], b = spec.size[1], c = spec.size[2];
  if (spec.shape == "half-ellipsoid") {
    const int sphere = gmsh::model::occ::addSphere(0, 0, 0, 1);
    gmsh::model::occ::dilate({{3, sphere}}, 0, 0, 0, a, b, c);
    // Remove z < 0 with a box twice the ellipsoid's size.
    const int box = gmsh::model::occ::addBox(-2 * a, -2 * b, -2 * c, 4 * a, 4 * b, 2 * c);
    gmsh::vectorpair out;
    std::vector<gmsh::vectorpair> out_map;
    gmsh::model::occ::cut({{3, sphere}}, {{3, box}}, out, out_map);
    if (out.size() != 1 || out[0].first != 3)
      throw std::runtime_error("half-ellipsoid boolean cut gave " + std::to_string(out.size()) +
                               " entities, expected 1 volume");
  } else {
    gmsh::model::occ::addBox(-a / 2, -b / 2, 0, a, b, c);
  }
  gmsh::model::occ::synchronize();
}

// The meshing step both shapes and scanned surfaces share: uniform size h, classic
// (deterministic) Delaunay, first order; then the tets as a validated TetMesh.
TetMesh MeshVolumeAtSize(double h, GmshSession& session, const std::string& context,
                         std::vector<std::string>* warnings) {
  gmsh::option::setNumber("Mesh.MeshSizeMin", h);
  gmsh::option::setNumber("Mesh.MeshSizeMax", h);
  gmsh::option::setNumber("Mesh.MeshSizeFromCurvature", 0);
  gmsh::option::setNumber("Mesh.MeshSizeFromPoints", 0);
  gmsh::option::setNumber("Mesh.MeshSizeExtendFromBoundary", 1);
  gmsh::option::setNumber("Mesh.Algorithm", 6);    // Frontal-Delaunay 2D
  gmsh::option::setNumber("Mesh.Algorithm3D", 1);  // Delaunay: deterministic (HXT is not)
  gmsh::option::setNumber("Mesh.Optimize", 1);
  gmsh::option::setNumber("Mesh.OptimizeNetgen", 0);
  gmsh::option::setNumber("Mesh.ElementOrder", 1);
  gmsh::model::mesh::generate(3);
  session.Check(context, warnings);
  return ExtractTetMesh(context);
}

// One meshing attempt at uniform size h: returns the extracted (not yet reordered) mesh.
TetMesh MeshAtSize(const ShapeSpec& spec, double h, GmshSession& session,
                   std::vector<std::string>* warnings) {
  const std::string context = SpecText(spec) + " at mesh size " + Fmt("%.4g", h * 1e3) + " mm";
  gmsh::clear();
  BuildGeometry(spec);
  session.Check(context + ": building the geometry", warnings);
  return MeshVolumeAtSize(h, session, context, warnings);
}

void AppendLog(std::string* log, const std::string& line) {
  if (log) *log += line + "\n";
}


// The mesh-size search shared by every generator: `mesh_at(h, warnings)` meshes at
// uniform size h (one Gmsh attempt in the caller's session). Starts from the node
// count model's size, then secant steps on log h vs log(nodes / target) (slope from the
// two latest attempts, the model's slope when that is noise-dominated), kept inside the
// bracket of sizes known to give too many / too few nodes; stops inside
// +-kAimTolerance, accepts up to kAcceptTolerance after kMaxMeshingAttempts or once the
// bracket is narrower than 1% (the count jumps there: no size is closer). A failed
// attempt is retried at h * 1.003, then 0.99, then 1.01 (Delaunay failures are local
// accidents).
// `thinnest` [m] is only quoted in the "too coarse" error (h_max is half of it).
// Returns the best mesh, renumbered with ReorderNodesForLocality.
TetMesh SearchMeshSize(const std::string& what, int target_nodes, const NodeCountModel& model, double h_max,
                       double thinnest,
                       const std::function<TetMesh(double, std::vector<std::string>*)>& mesh_at_size,
                       std::string* log) {
  const double target = target_nodes;
  const double h_min = h_max * 1e-3;
  struct Attempt {
    double log_h;
    double error;  // log(nodes / target)
    int nodes;
  };
  std::vector<Attempt> attempts;
  std::optional<TetMesh> best;
  double best_error = 0.0;
  double best_h = 0.0;
  auto relative = [](double e) { return std::exp(e) - 1.0; };

  auto mesh_at = [&](double h) {
    const auto t0 = std::chrono::steady_clock::now();
    TetMesh mesh;
    std::vector<std::string> warnings;
    // Retry at slightly different sizes: Delaunay failures are local accidents.
    const double h0 = h;
    const double retry_factors[] = {1.003, 0.99, 1.01};
    for (int retry = 0;; ++retry) {
      try {
        mesh = CallGmsh("meshing " + what, [&] { return mesh_at_size(h, &warnings); });
        break;
      } catch (const std::exception& e) {
        AppendLog(log, std::string("  meshing failed: ") + e.what());
        if (gmsh_needs_restart || retry == 3) throw;  // (Gmsh is unusable until the next session)
        h = h0 * retry_factors[retry];
      }
    }
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    for (const auto& line : warnings) AppendLog(log, "  gmsh: " + line);
    const double error = std::log(mesh.num_nodes() / target);
    AppendLog(log, "mesh size " + Fmt("%.6g", h * 1e3) + " mm -> " + std::to_string(mesh.num_nodes()) +
                       " nodes (" + Fmt("%+.2f", 100.0 * relative(error)) + "% of target " +
                       std::to_string(target_nodes) + "), " + std::to_string(mesh.num_tets()) +
                       " tets, " + Fmt("%.2f", seconds) + " s");
    attempts.push_back({std::log(h), error, mesh.num_nodes()});
    if (!best || std::abs(error) < std::abs(best_error)) {
      best = std::move(mesh);
      best_error = error;
      best_h = h;
    }
    return error;
  };

  double h = std::clamp(model.SizeFor(target), h_min, h_max);
  for (int i = 0; i < kMaxMeshingAttempts; ++i) {
    const double error = mesh_at(h);
    if (std::abs(error) <= std::log1p(kAimTolerance)) break;
    const double log_h = attempts.back().log_h;
    if (error > 0 && h >= h_max * (1 - 1e-12)) {
      const int coarsest_nodes = attempts.back().nodes;
      throw std::runtime_error(
          "cannot mesh " + what + ": the coarsest allowed mesh (size " + Fmt("%.4g", h_max * 1e3) +
          " mm = half the " + Fmt("%.4g", thinnest * 1e3) +
          " mm thickness, for at least 3 nodes through it) already has " + std::to_string(coarsest_nodes) +
          " nodes; ask for at least " +
          std::to_string(static_cast<int>(std::ceil(coarsest_nodes / (1 + kAcceptTolerance)))) +
          " nodes or a thicker shape");
    }
    if (error < 0 && h <= h_min * (1 + 1e-12))
      throw std::runtime_error("cannot mesh " + what + ": too many nodes for the size");
    // Bracket from all attempts: largest log_h with too many nodes, smallest with too few.
    double lo = -INFINITY, hi = INFINITY;  // lo: error > 0 (too fine), hi: error < 0
    for (const auto& a : attempts) {
      if (a.error > 0) lo = std::max(lo, a.log_h);
      if (a.error < 0) hi = std::min(hi, a.log_h);
    }
    // A bracket narrower than 1% of h whose ends are both outside the aim straddles a
    // jump of the node count (a smooth count changes by ~2.7% there: one end would be
    // inside): a row of nodes appears along a feature about as thin as h. No size in
    // between does better.
    if (std::isfinite(lo) && std::isfinite(hi) && hi - lo < 1e-2 &&
        std::abs(best_error) <= std::log1p(kAcceptTolerance)) {
      AppendLog(log, "node count jumps across mesh size " + Fmt("%.6g", std::exp(lo) * 1e3) + ".." +
                         Fmt("%.6g", std::exp(hi) * 1e3) + " mm: stopping");
      break;
    }
    // Secant through the two most recent attempts, else the model's slope.
    double slope = model.Slope(std::exp(log_h));
    if (attempts.size() >= 2) {
      const Attempt& p = attempts[attempts.size() - 2];
      const Attempt& q = attempts.back();
      if (q.log_h != p.log_h) {
        const double s = (q.error - p.error) / (q.log_h - p.log_h);
        if (s < -0.5 && s > -10.0) slope = s;  // reject noise-dominated slopes
      }
    }
    double next = log_h - error / slope;
    if (std::isfinite(lo) && std::isfinite(hi)) {
      // Inside the bracket, and not hugging one end (guards against noisy secants).
      const double margin = 0.1 * (hi - lo);
      if (!(next > lo + margin && next < hi - margin)) next = 0.5 * (lo + hi);
    }
    double next_h = std::clamp(std::exp(next), h_min, h_max);
    for (const auto& a : attempts) {
      if (std::abs(std::log(next_h) - a.log_h) < 1e-9) next_h *= 1.0005;  // never repeat a size
    }
    h = next_h;
  }
  if (std::abs(best_error) > std::log1p(kAcceptTolerance)) {
    throw std::runtime_error("cannot mesh " + what + ": best of " + std::to_string(attempts.size()) +
                             " attempts has " + std::to_string(best->num_nodes()) + " nodes (" +
                             Fmt("%+.2f", 100.0 * relative(best_error)) + "%), expected within " +
                             Fmt("%.1f", 100.0 * kAcceptTolerance) + "%");
  }
  AppendLog(log, "chose mesh size " + Fmt("%.6g", best_h * 1e3) + " mm: " + std::to_string(best->num_nodes()) +
                     " nodes, " + std::to_string(best->num_tets()) + " tets");
  return ReorderNodesForLocality(*best);
}

}  // namespace

Eigen::Vector3d DefaultShapeSizeMm(const std::string& shape) {
  if (shape == "half-ellipsoid") return {100, 70, 60};
  if (shape == "slab") return {200, 150, 10};
  throw std::invalid_argument("unknown shape '" + shape + "', expected 'half-ellipsoid' or 'slab'");
}

Eigen::Vector3d DefaultShapeSize(const std::string& shape) { return 1e-3 * DefaultShapeSizeMm(shape); }

ShapeSpec ResolveShapeSpec(const ShapeSpec& spec) {
  ShapeSpec out = spec;
  const Eigen::Vector3d defaults = DefaultShapeSize(spec.shape);
  if (out.size.isZero(0.0)) out.size = defaults;
  for (int d = 0; d < 3; ++d) {
    if (!std::isfinite(out.size[d]) || out.size[d] <= 0.0)
      throw std::invalid_argument("shape size component " + std::to_string(d) + " is " +
                                  CountText(out.size[d]) + " m, expected a positive finite length");
  }
  if (out.target_nodes < kMinTargetNodes || out.target_nodes > kMaxTargetNodes)
    throw std::invalid_argument("target_nodes is " + std::to_string(out.target_nodes) + ", expected " +
                                std::to_string(kMinTargetNodes) + ".." + std::to_string(kMaxTargetNodes));
  return out;
}

double ShapeVolume(const ShapeSpec& spec) {
  const Eigen::Vector3d defaults = DefaultShapeSize(spec.shape);  // throws for an unknown shape
  const Eigen::Vector3d s = spec.size.isZero(0.0) ? defaults : spec.size;
  if (spec.shape == "half-ellipsoid") return 2.0 / 3.0 * std::numbers::pi * s[0] * s[1] * s[2];
  return s[0] * s[1] * s[2];
}

TetMesh LoadGmshMesh(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw std::runtime_error("mesh file '" + path + "' does not exist");
  if (!fs::is_regular_file(path, ec))
    throw std::runtime_error("mesh file '" + path + "' is not a regular file");
  {
    // Gmsh would run a non-mesh file as a .geo script (which can execute commands):
    // only hand it files that start like a .msh file.
    std::ifstream in(path, std::ios::binary);
    if (!in) throw std::runtime_error("cannot open mesh file '" + path + "' for reading");
    std::string head(64, '\0');
    in.read(head.data(), static_cast<std::streamsize>(head.size()));
    head.resize(static_cast<size_t>(in.gcount()));
    const size_t start = head.find_first_not_of(" \t\r\n");
    if (start == std::string::npos || head.compare(start, 11, "$MeshFormat") != 0) {
      std::string shown = head.substr(0, std::min<size_t>(head.find('\n'), 32));
      for (char& ch : shown)
        if (static_cast<unsigned char>(ch) < 32 || static_cast<unsigned char>(ch) > 126) ch = '?';
      throw std::runtime_error("mesh file '" + path + "' is not a Gmsh .msh file: expected it to start with "
                               "'$MeshFormat', got '" + shown + "'");
    }
  }
  GmshSession session;
  const std::string context = "mesh file '" + path + "'";
  return CallGmsh(context, [&] {
    gmsh::open(path);
    session.Check(context);
    return ExtractTetMesh(context);
  });
}

TetMesh GenerateMesh(const ShapeSpec& spec_in, std::string* log) {
  const ShapeSpec spec = ResolveShapeSpec(spec_in);
  const double h_max = ThinnestExtent(spec) / 2.0;  // >= 3 nodes through the thickness
  const std::string what = SpecText(spec) + " with " + std::to_string(spec.target_nodes) + " nodes";
  GmshSession session;
  const NodeCountModel model{0.685 * ShapeVolume(spec), 0.867 * ShapeSurfaceArea(spec)};
  return SearchMeshSize(
      what, spec.target_nodes, model, h_max, ThinnestExtent(spec),
      [&](double h, std::vector<std::string>* warnings) { return MeshAtSize(spec, h, session, warnings); }, log);
}

namespace {

// Loads the closed surface into the current (empty) model as one discrete surface,
// splits it into reparametrisable patches at creases sharper than the feature angle
// (classifySurfaces, then createGeometry: Gmsh tutorial t13) and closes the volume.
// Returns a description ("N patches, M curves").
std::string BuildSurfaceGeometry(const ClosedSurface& surface, double feature_angle_deg, GmshSession& session,
                                 const std::string& context, std::vector<std::string>* warnings) {
  gmsh::clear();
  gmsh::model::add("surface");
  const int entity = gmsh::model::addDiscreteEntity(2);
  std::vector<std::size_t> node_tags(static_cast<size_t>(surface.vertices.cols()));
  std::vector<double> coords(3 * node_tags.size());
  for (size_t i = 0; i < node_tags.size(); ++i) {
    node_tags[i] = i + 1;
    for (int d = 0; d < 3; ++d) coords[3 * i + d] = surface.vertices(d, static_cast<Eigen::Index>(i));
  }
  gmsh::model::mesh::addNodes(2, entity, node_tags, coords);
  std::vector<std::size_t> element_tags(surface.triangles.size()), connectivity(3 * surface.triangles.size());
  for (size_t k = 0; k < surface.triangles.size(); ++k) {
    element_tags[k] = k + 1;
    for (int i = 0; i < 3; ++i) connectivity[3 * k + i] = static_cast<std::size_t>(surface.triangles[k][i]) + 1;
  }
  constexpr int kGmshTriangle3 = 2;
  gmsh::model::mesh::addElementsByType(entity, kGmshTriangle3, element_tags, connectivity);
  session.Check(context + ": loading the surface", warnings);
  gmsh::model::mesh::classifySurfaces(feature_angle_deg * std::numbers::pi / 180.0, /*boundary=*/true,
                                      /*forReparametrization=*/true, /*curveAngle=*/std::numbers::pi);
  gmsh::model::mesh::createGeometry();
  session.Check(context + ": classifying and parametrising the surface", warnings);
  gmsh::vectorpair surfaces, curves;
  gmsh::model::getEntities(surfaces, 2);
  gmsh::model::getEntities(curves, 1);
  std::vector<int> surface_tags;
  for (const auto& [dim, tag] : surfaces) surface_tags.push_back(tag);
  const int loop = gmsh::model::geo::addSurfaceLoop(surface_tags);
  gmsh::model::geo::addVolume({loop});
  gmsh::model::geo::synchronize();
  session.Check(context + ": building the volume", warnings);
  return std::to_string(surfaces.size()) + " patches, " + std::to_string(curves.size()) + " curves";
}

// One meshing attempt at uniform size h: the geometry built again from the surface
// (Gmsh 4.8 cannot remesh discrete patches after mesh::clear: "unable to recover the
// edge"), the patches remeshed and the volume filled.
TetMesh MeshSurfaceAtSize(const ClosedSurface& surface, double feature_angle_deg, double h, GmshSession& session,
                          const std::string& what, std::vector<std::string>* warnings, std::string* patches) {
  const std::string context = what + " at mesh size " + Fmt("%.4g", h * 1e3) + " mm";
  *patches = BuildSurfaceGeometry(surface, feature_angle_deg, session, context, warnings);
  return MeshVolumeAtSize(h, session, context, warnings);
}

}  // namespace

TetMesh GenerateMeshFromSurface(const ClosedSurface& surface, int target_nodes, std::string* log,
                                double feature_angle_deg) {
  ValidateClosedSurface(surface);
  if (target_nodes < kMinTargetNodes || target_nodes > kMaxTargetNodes)
    throw std::invalid_argument("target_nodes is " + std::to_string(target_nodes) + ", expected " +
                                std::to_string(kMinTargetNodes) + ".." + std::to_string(kMaxTargetNodes));
  if (!(feature_angle_deg > 0.0 && feature_angle_deg < 180.0))
    throw std::invalid_argument("feature_angle_deg is " + Fmt("%g", feature_angle_deg) + ", expected in (0, 180)");
  const Eigen::Vector3d extent = surface.vertices.rowwise().maxCoeff() - surface.vertices.rowwise().minCoeff();
  const double thinnest = extent.minCoeff();
  const double volume = ClosedSurfaceVolume(surface);
  const std::string what = "closed surface (" + CountText(extent[0] * 1e3) + "x" + CountText(extent[1] * 1e3) + "x" +
                           CountText(extent[2] * 1e3) + " mm, " + Fmt("%.6g", volume * 1e6) + " cm^3) with " +
                           std::to_string(target_nodes) + " nodes";
  GmshSession session;
  const NodeCountModel model{0.685 * volume, 0.867 * ClosedSurfaceArea(surface)};
  std::string patches;
  TetMesh mesh = SearchMeshSize(
      what, target_nodes, model, thinnest / 2.0, thinnest,
      [&](double h, std::vector<std::string>* attempt_warnings) {
        return MeshSurfaceAtSize(surface, feature_angle_deg, h, session, "meshing " + what, attempt_warnings,
                                 &patches);
      },
      log);
  AppendLog(log, "surface of " + std::to_string(surface.triangles.size()) + " triangles in " + patches);
  return mesh;
}

namespace {

// Gmsh writes the mesh to `file` (it does not check its own writes: VerifyWritten does).
void WriteWithGmsh(const TetMesh& mesh, const std::string& file, double version, bool binary,
                   const std::string& context) {
  GmshSession session;
  CallGmsh(context, [&] {
    gmsh::model::add("softservo");
    const int volume = gmsh::model::addDiscreteEntity(3);
    std::vector<std::size_t> node_tags(static_cast<size_t>(mesh.num_nodes()));
    std::vector<double> coords(3 * node_tags.size());
    for (int i = 0; i < mesh.num_nodes(); ++i) {
      node_tags[i] = static_cast<std::size_t>(i) + 1;
      for (int d = 0; d < 3; ++d) coords[3 * i + d] = mesh.nodes(d, i);
    }
    gmsh::model::mesh::addNodes(3, volume, node_tags, coords);
    std::vector<std::size_t> element_tags(static_cast<size_t>(mesh.num_tets()));
    std::vector<std::size_t> connectivity(4 * element_tags.size());
    for (int t = 0; t < mesh.num_tets(); ++t) {
      element_tags[t] = static_cast<std::size_t>(t) + 1;
      for (int k = 0; k < 4; ++k) connectivity[4 * t + k] = static_cast<std::size_t>(mesh.tets[t][k]) + 1;
    }
    gmsh::model::mesh::addElementsByType(volume, kGmshTet4, element_tags, connectivity);
    gmsh::option::setNumber("Mesh.MshFileVersion", version);
    gmsh::option::setNumber("Mesh.Binary", binary ? 1 : 0);
    gmsh::option::setNumber("Mesh.SaveAll", 1);
    gmsh::write(file);
    gmsh::option::setNumber("Mesh.Binary", 0);
    session.Check(context);
  });
}

// Why a write in `dir` may have come out short: a full disk, a file size limit.
std::string WriteFailureCause(const fs::path& file) {
  struct statvfs vfs {};
  if (::statvfs(file.parent_path().empty() ? "." : file.parent_path().c_str(), &vfs) == 0 && vfs.f_bavail == 0)
    return "No space left on device";
  struct rlimit limit {};
  std::error_code ec;
  const auto size = fs::file_size(file, ec);
  if (::getrlimit(RLIMIT_FSIZE, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY && !ec && size >= limit.rlim_cur)
    return "File too large (the file size limit)";
  return "a write failed";
}

// Reads back what Gmsh wrote: the same nodes (exactly in binary; ASCII keeps 16 digits)
// and tets, or IoError naming `path` (Gmsh ignores failed writes: a full disk would leave
// a truncated file).
void VerifyWritten(const TetMesh& mesh, const std::string& temp, const std::string& path) {
  std::string problem;
  try {
    const TetMesh back = LoadGmshMesh(temp);
    if (back.num_nodes() != mesh.num_nodes() || back.tets != mesh.tets)
      problem = "reads back with " + std::to_string(back.num_nodes()) + " nodes and " + std::to_string(back.num_tets()) +
                " tets";
    else if (!back.nodes.isApprox(mesh.nodes, 1e-12))
      problem = "reads back with other node positions";
  } catch (const std::exception& e) {
    problem = std::string("does not read back (") + e.what() + ")";
  }
  if (!problem.empty())
    throw IoError(path + ": cannot write: " + WriteFailureCause(temp) + " (the file Gmsh wrote " + problem + ")");
}

}  // namespace

void SaveGmshMesh(const TetMesh& mesh, const std::string& path, double version, bool binary) {
  if (version != 4.1 && version != 2.2)
    throw std::invalid_argument("cannot write mesh file '" + path + "': MSH version " +
                                Fmt("%g", version) + " requested, expected 4.1 or 2.2");
  if (fs::path(path).extension() != ".msh")
    throw std::invalid_argument("cannot write mesh file '" + path + "': expected a .msh extension");
  if (mesh.num_nodes() == 0 || mesh.num_tets() == 0)
    throw std::invalid_argument("cannot write mesh file '" + path + "': the mesh is empty");
  TemporaryFile temp(TemporaryPathFor(path));
  try {
    WriteWithGmsh(mesh, temp.path(), version, binary, "writing mesh file '" + path + "'");
  } catch (const std::exception& e) {
    throw IoError(e.what());
  }
  std::error_code ec;
  if (!fs::exists(temp.path(), ec)) throw IoError(path + ": cannot write: Gmsh wrote no file");
  VerifyWritten(mesh, temp.path(), path);
  if (::rename(temp.path().c_str(), path.c_str()) != 0) throw IoErrorFromErrno(path, "cannot rename into place", errno);
  temp.Release();
}

namespace {

// What is wrong with a cache entry ("" if nothing): its checksum file, then the mesh.
std::string CacheEntryProblem(const fs::path& file, const std::function<bool(const TetMesh&)>& accept, TetMesh& mesh) {
  std::ifstream in(file, std::ios::binary), sum_in(file.string() + ".sha256");
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>()), sum;
  if (!in.eof() && in.fail()) return "cannot read it";
  if (!(sum_in >> sum)) return "it has no checksum (" + file.filename().string() + ".sha256)";
  if (sum != Sha256Hex(bytes)) return "its content does not match its checksum (changed since it was written)";
  try {
    mesh = LoadGmshMesh(file.string());
  } catch (const std::exception& e) {
    return std::string("it does not load: ") + e.what();
  }
  if (accept && !accept(mesh)) return "it does not match what was asked";
  return "";
}

}  // namespace

TetMesh CachedMesh(const std::string& path, const std::function<TetMesh()>& make,
                   const std::function<bool(const TetMesh&)>& accept,
                   const std::function<void(const std::string&)>& log) {
  const fs::path file(path);
  std::error_code ec;
  if (fs::exists(file, ec)) {
    TetMesh mesh;
    const std::string problem = CacheEntryProblem(file, accept, mesh);
    if (problem.empty()) return mesh;
    const std::string line = "mesh cache: " + path + ": " + problem + "; making it again";
    if (log) log(line);
    else std::fprintf(stderr, "%s\n", line.c_str());
  }
  TetMesh mesh = make();
  fs::create_directories(file.parent_path(), ec);
  if (ec) throw IoError("cannot create mesh cache directory '" + file.parent_path().string() + "': " + ec.message());
  SaveGmshMesh(mesh, path, 4.1, /*binary=*/true);
  std::ifstream in(file, std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw IoError(path + ": cannot read back the entry just written");
  WriteFileAtomic(path + ".sha256", Sha256Hex(bytes) + "  " + file.filename().string() + "\n");
  return mesh;
}

std::string MeshCacheFileName(const ShapeSpec& spec_in) {
  const ShapeSpec spec = ResolveShapeSpec(spec_in);
  return spec.shape + "-" + CountText(spec.size[0] * 1e3) + "x" + CountText(spec.size[1] * 1e3) + "x" +
         CountText(spec.size[2] * 1e3) + "mm-" + std::to_string(spec.target_nodes) + ".msh";
}

TetMesh GenerateMeshCached(const ShapeSpec& spec, const std::string& cache_dir,
                           const std::function<void(const std::string&)>& log) {
  if (cache_dir.empty()) return GenerateMesh(spec);
  return CachedMesh(
      (fs::path(cache_dir) / MeshCacheFileName(spec)).string(), [&] { return GenerateMesh(spec); },
      [&](const TetMesh& mesh) {
        return std::abs(mesh.num_nodes() / static_cast<double>(spec.target_nodes) - 1.0) <= kAcceptTolerance;
      },
      log);
}

}  // namespace softservo::io
