#include "core/model/msm.h"

#include "core/model/spring_kernel.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <numbers>
#include <sstream>


namespace softservo {
namespace {

std::string Fmt(double value) {
  std::ostringstream out;
  out.precision(6);
  out << value;
  return out.str();
}

}  // namespace

std::string StabilityReport::Describe() const {
  std::ostringstream out;
  out.precision(6);
  out << "stability (must be < 4): per-node bound dt^2*lambda_i/m + 2*dt*D/m = " << worst_margin
      << " at node " << worst_node << " (" << (per_node_ok ? "ok" : "fails") << ", largest dt "
      << per_node_max_dt << " s); spectral bound " << spectral_margin << " ("
      << (spectral_ok ? "ok" : "fails") << "); largest stable dt = " << max_stable_dt << " s ("
      << 1.0 / max_stable_dt << " Hz); paper's criterion k_max < m/(pi^2 dt^2) = " << paper_k_limit
      << " N/m is " << (paper_criterion_ok ? "met" : "NOT met");
  return out.str();
}

std::string Fault::Describe() const {
  if (kind == FaultKind::kNone) return "no fault";
  std::ostringstream out;
  out << FaultKindName(kind) << " at step " << step << ", "
      << (kind == FaultKind::kDegenerateSpring ? "spring " : "node ") << node;
  return out.str();
}

std::vector<int32_t> NodesBelow(const Eigen::Matrix3Xd& rest_position, int axis, double threshold) {
  std::vector<int32_t> out;
  for (int i = 0; i < rest_position.cols(); ++i)
    if (rest_position(axis, i) < threshold) out.push_back(i);
  return out;
}

MsmModel BuildMsmModelFromSprings(const Eigen::Matrix3Xd& rest_position,
                                  const std::vector<std::array<int32_t, 2>>& springs,
                                  const Eigen::VectorXd& node_volume, const MsmParams& p,
                                  const std::vector<int32_t>& fixed,
                                  const std::vector<int32_t>& manipulated, bool allow_unstable) {
  const int n = static_cast<int>(rest_position.cols());
  auto fail = [](const std::string& what) { throw MsmBuildError("MSM parameters: " + what); };
  // validate parameters, every problem named
  for (int a = 0; a < 3; ++a)
    if (!(p.stiffness[a] > 0) || !std::isfinite(p.stiffness[a]))
      fail("stiffness[" + std::to_string(a) + "]: expected > 0 N/m, got " + Fmt(p.stiffness[a]));
  if (!(p.dt > 0) || !std::isfinite(p.dt)) fail("dt: expected > 0 s, got " + Fmt(p.dt));
  if (!std::isfinite(p.damping)) fail("damping: expected finite, got " + Fmt(p.damping));
  if (p.node_mass <= 0 && !(p.damping > 0))
    fail("node_mass: expected > 0 kg (or damping > 0 to derive it), got " + Fmt(p.node_mass));
  if (!(p.weight_density >= 0)) fail("weight_density: expected >= 0 kg/m^3, got " + Fmt(p.weight_density));
  if (!p.spring_stiffness_scale.empty() && p.spring_stiffness_scale.size() != springs.size())
    fail("spring_stiffness_scale: expected " + std::to_string(springs.size()) + " entries, got " +
         std::to_string(p.spring_stiffness_scale.size()));
  if (node_volume.size() != n) fail("node_volume: size mismatch");

  MsmModel m;
  m.num_nodes = n;
  m.num_springs = static_cast<int>(springs.size());
  m.dt = p.dt;
  m.rest_position = rest_position;
  m.spring_a.resize(m.num_springs);
  m.spring_b.resize(m.num_springs);
  m.rest_length.resize(m.num_springs);
  m.spring_k.resize(3, m.num_springs);
  double k_max = 0;
  for (int s = 0; s < m.num_springs; ++s) {
    const auto [a, b] = springs[s];
    if (a < 0 || b < 0 || a >= n || b >= n || a == b)
      fail("spring " + std::to_string(s) + ": bad node indices (" + std::to_string(a) + ", " +
           std::to_string(b) + ")");
    m.spring_a[s] = a;
    m.spring_b[s] = b;
    m.rest_length[s] = (rest_position.col(b) - rest_position.col(a)).norm();
    if (!(m.rest_length[s] > 0)) fail("spring " + std::to_string(s) + ": zero rest length");
    const double scale = p.spring_stiffness_scale.empty() ? 1.0 : p.spring_stiffness_scale[s];
    if (!(scale > 0)) fail("spring_stiffness_scale[" + std::to_string(s) + "]: expected > 0");
    m.spring_k.col(s) = p.stiffness * scale;
    k_max = std::max(k_max, m.spring_k.col(s).maxCoeff());
  }
  m.k_max = k_max;
  const double stiff_max = p.stiffness.maxCoeff();
  const double node_mass = p.node_mass > 0 ? p.node_mass : p.damping * p.damping / (4.0 * stiff_max);
  const double damping = p.damping >= 0 ? p.damping : 2.0 * std::sqrt(node_mass * stiff_max);

  m.kind.assign(n, NodeKind::kFree);
  for (int32_t i : fixed) {
    if (i < 0 || i >= n) fail("fixed node " + std::to_string(i) + " out of range");
    m.kind[i] = NodeKind::kFixed;
  }
  for (int32_t i : manipulated) {
    if (i < 0 || i >= n) fail("manipulated node " + std::to_string(i) + " out of range");
    if (m.kind[i] == NodeKind::kFixed)
      fail("node " + std::to_string(i) + " is both fixed and manipulated");
    m.kind[i] = NodeKind::kManipulated;
  }
  for (int i = 0; i < n; ++i) {
    if (m.kind[i] == NodeKind::kFixed) m.fixed.push_back(i);
    if (m.kind[i] == NodeKind::kManipulated) m.manipulated.push_back(i);
  }
  m.mass = Eigen::VectorXd::Constant(n, node_mass);
  m.inv_mass.resize(n);
  for (int i = 0; i < n; ++i) m.inv_mass[i] = m.kind[i] == NodeKind::kFree ? 1.0 / node_mass : 0.0;
  m.damping = Eigen::VectorXd::Constant(n, damping);
  m.weight.resize(3, n);
  for (int i = 0; i < n; ++i) m.weight.col(i) = p.weight_density * node_volume[i] * p.gravity;
  m.table = p.table;
  m.table_z = p.table_z;
  m.table_stiffness = p.table_stiffness > 0 ? p.table_stiffness : k_max;
  m.divergence_radius = p.divergence_radius;

  m.stability = CheckStability(m);
  if (!m.stability.ok && !allow_unstable)
    throw MsmBuildError("MSM is numerically unstable: " + m.stability.Describe());
  return m;
}

MsmModel BuildMsmModel(const TetMesh& mesh, const MsmParams& params, const std::vector<int32_t>& fixed,
                       const std::vector<int32_t>& manipulated, bool allow_unstable) {
  return BuildMsmModelFromSprings(mesh.nodes, mesh.edges, mesh.node_volume, params, fixed, manipulated,
                                  allow_unstable);
}

namespace {

// largest dt with dt^2 L + 2 dt A = 4
double MaxDt(double L, double A) { return L > 0 ? (-A + std::sqrt(A * A + 4.0 * L)) / L : 2.0 / A; }

// lambda_max of M^-1 K at rest (K = -dF/dx of the springs, free DOFs only) by power
// iteration from a fixed start vector; Rayleigh-type estimate |K u| / |u| of M^-1 K.
double SpectralRadius(const MsmModel& m) {
  const int n = m.num_nodes;
  Eigen::Matrix3Xd u(3, n), w(3, n);
  for (int i = 0; i < n; ++i)  // deterministic, rich in high-frequency content
    for (int c = 0; c < 3; ++c) u(c, i) = (m.kind[i] == NodeKind::kFree) ? (((i * 7 + c * 3) % 5) - 2.0 + 0.5) : 0.0;
  double lambda = 0;
  for (int iter = 0; iter < 400; ++iter) {
    const double norm = u.norm();
    if (!(norm > 0)) return 0;
    u /= norm;
    w.setZero();
    for (int s = 0; s < m.num_springs; ++s) {
      const int a = m.spring_a[s], b = m.spring_b[s];
      const Eigen::Vector3d nrm = (m.rest_position.col(b) - m.rest_position.col(a)) / m.rest_length[s];
      const Eigen::Vector3d r = m.spring_k.col(s).cwiseProduct(nrm * nrm.dot(u.col(b) - u.col(a)));
      w.col(a) -= r;  // K u = -(f) for displacement u
      w.col(b) += r;
    }
    for (int i = 0; i < n; ++i) w.col(i) *= m.inv_mass[i];
    const double next = w.norm();
    if (iter > 50 && std::abs(next - lambda) < 1e-7 * next) return next;
    lambda = next;
    u = w;
  }
  return lambda;
}

}  // namespace

StabilityReport CheckStability(const MsmModel& m) {
  // bound 1: Gershgorin row bound of dF/dx at rest, block-wise with |K_ij| <= k_max,ij:
  // diagonal block sum_j k_ij, off-diagonal blocks k_ij for free neighbours j.
  Eigen::VectorXd lambda = Eigen::VectorXd::Zero(m.num_nodes);
  for (int s = 0; s < m.num_springs; ++s) {
    const double k = m.spring_k.col(s).maxCoeff();
    const int a = m.spring_a[s], b = m.spring_b[s];
    lambda[a] += k * (m.kind[b] == NodeKind::kFree ? 2.0 : 1.0);
    lambda[b] += k * (m.kind[a] == NodeKind::kFree ? 2.0 : 1.0);
  }
  StabilityReport r;
  r.per_node_max_dt = std::numeric_limits<double>::infinity();
  double m_min = std::numeric_limits<double>::infinity(), a_max = 0;
  const double dt = m.dt;
  const double k_table = m.table ? m.table_stiffness : 0.0;
  for (int i = 0; i < m.num_nodes; ++i) {
    if (m.kind[i] != NodeKind::kFree) continue;
    const double L = (lambda[i] + k_table) / m.mass[i];
    const double A = m.damping[i] / m.mass[i];
    const double margin = dt * dt * L + 2.0 * dt * A;
    if (margin > r.worst_margin || r.worst_node < 0) {
      r.worst_margin = margin;
      r.worst_node = i;
    }
    r.per_node_max_dt = std::min(r.per_node_max_dt, MaxDt(L, A));
    m_min = std::min(m_min, m.mass[i]);
    a_max = std::max(a_max, A);
  }
  if (r.worst_node < 0) {  // nothing free: trivially stable
    r.ok = r.per_node_ok = r.spectral_ok = r.paper_criterion_ok = true;
    r.max_stable_dt = r.per_node_max_dt;
    return r;
  }
  r.per_node_ok = r.worst_margin < 4.0;
  // bound 2: spectral radius with a 5 % margin
  r.spectral_lambda = 1.05 * SpectralRadius(m) + k_table / m_min;
  r.spectral_margin = dt * dt * r.spectral_lambda + 2.0 * dt * a_max;
  r.spectral_ok = r.spectral_margin < 4.0;
  r.max_stable_dt = r.per_node_ok ? r.per_node_max_dt : MaxDt(r.spectral_lambda, a_max);
  r.paper_k_limit = m_min / (std::numbers::pi * std::numbers::pi * dt * dt);
  r.paper_criterion_ok = m.k_max < r.paper_k_limit;
  r.ok = r.per_node_ok || r.spectral_ok;
  return r;
}

MsmState MakeRestState(const MsmModel& model) {
  MsmState s;
  s.x = model.rest_position;
  s.v = Eigen::Matrix3Xd::Zero(3, model.num_nodes);
  return s;
}

namespace {

// External forces in the plain order per element: f = w - D v; f += f_c; f_z += k_t pen.
inline void ExternalForces(const MsmModel& m, const double* __restrict xp, const double* __restrict vp,
                           const double* __restrict cp, double* __restrict fp) {
  const int n = m.num_nodes;
  const double* wp = m.weight.data();
  const double* dp = m.damping.data();
  const bool table = m.table;
  const double tz = m.table_z, kt = m.table_stiffness;
  for (int i = 0; i < n; ++i) {
    const double d = dp[i];
    double f0 = wp[3 * i] - d * vp[3 * i];
    double f1 = wp[3 * i + 1] - d * vp[3 * i + 1];
    double f2 = wp[3 * i + 2] - d * vp[3 * i + 2];
    if (cp) {
      f0 = f0 + cp[3 * i];
      f1 = f1 + cp[3 * i + 1];
      f2 = f2 + cp[3 * i + 2];
    }
    if (table) {
      const double pen = tz - xp[3 * i + 2];
      if (pen > 0) f2 += kt * pen;
    }
    fp[3 * i] = f0;
    fp[3 * i + 1] = f1;
    fp[3 * i + 2] = f2;
  }
}

}  // namespace

int ComputeForces(const MsmModel& m, const Eigen::Matrix3Xd& x, const Eigen::Matrix3Xd& v,
                  const Eigen::Matrix3Xd* constraint_force, Eigen::Matrix3Xd& f, Eigen::VectorXd* spring_alpha) {
  if (spring_alpha && spring_alpha->size() != m.num_springs) spring_alpha->resize(m.num_springs);
  ExternalForces(m, x.data(), v.data(), constraint_force ? constraint_force->data() : nullptr, f.data());
  return detail::AddSpringForces(m, x.data(), f.data(), spring_alpha ? spring_alpha->data() : nullptr);
}

bool StepMsm(const MsmModel& m, MsmState& s, const Eigen::Matrix3Xd* manipulated_next,
             const Eigen::Matrix3Xd* constraint_force, MsmScratch& scratch) {
  if (s.fault) return false;
  const int degenerate = ComputeForces(m, s.x, s.v, constraint_force, scratch.force);
  if (degenerate >= 0) {
    s.fault = {FaultKind::kDegenerateSpring, s.step, degenerate};
    return false;
  }
  return IntegrateStep(m, s, scratch.force, manipulated_next);
}

bool IntegrateStep(const MsmModel& m, MsmState& s, const Eigen::Matrix3Xd& force,
                   const Eigen::Matrix3Xd* manipulated_next) {
  // (3)-(4) on free nodes
  const double dt = m.dt;
  const double r2 = m.divergence_radius * m.divergence_radius;
  double* xp = s.x.data();
  double* vp = s.v.data();
  const double* fp = force.data();
  const double* rp = m.rest_position.data();
  int bad_node = -1;
  FaultKind bad_kind = FaultKind::kNone;
  for (int i = 0; i < m.num_nodes; ++i) {
    const double im = m.inv_mass[i];
    if (im == 0.0) continue;
    double dist2 = 0;
    bool finite = true;
    for (int c = 0; c < 3; ++c) {
      vp[3 * i + c] += dt * fp[3 * i + c] * im;
      xp[3 * i + c] += dt * vp[3 * i + c];
      const double d = xp[3 * i + c] - rp[3 * i + c];
      dist2 += d * d;
      finite = finite && std::isfinite(vp[3 * i + c]);
    }
    if (bad_node < 0 && (!finite || !std::isfinite(dist2))) {
      bad_node = i;
      bad_kind = FaultKind::kNonFinite;
    } else if (bad_node < 0 && dist2 > r2) {
      bad_node = i;
      bad_kind = FaultKind::kDivergence;
    }
  }
  // kinematic manipulated nodes
  if (manipulated_next) {
    for (size_t k = 0; k < m.manipulated.size(); ++k) {
      const int i = m.manipulated[k];
      s.v.col(i) = (manipulated_next->col(k) - s.x.col(i)) / dt;
      s.x.col(i) = manipulated_next->col(k);
    }
  } else {
    for (int i : m.manipulated) s.v.col(i).setZero();
  }
  s.t += dt;
  ++s.step;
  if (bad_node >= 0) {
    s.fault = {bad_kind, s.step, bad_node};
    return false;
  }
  return true;
}

void SetManipulatedPositions(const MsmModel& m, MsmState& s, const Eigen::Matrix3Xd& pos) {
  for (size_t k = 0; k < m.manipulated.size(); ++k) s.x.col(m.manipulated[k]) = pos.col(k);
}

Energy ComputeEnergy(const MsmModel& m, const MsmState& s) {
  Energy e;
  for (int i = 0; i < m.num_nodes; ++i) {
    if (m.kind[i] == NodeKind::kFree) e.kinetic += 0.5 * m.mass[i] * s.v.col(i).squaredNorm();
    e.gravity -= m.weight.col(i).dot(s.x.col(i));
    if (m.table) {
      const double pen = m.table_z - s.x(2, i);
      if (pen > 0) e.table += 0.5 * m.table_stiffness * pen * pen;
    }
  }
  for (int sp = 0; sp < m.num_springs; ++sp) {
    const Eigen::Vector3d d = s.x.col(m.spring_b[sp]) - s.x.col(m.spring_a[sp]);
    const double len = d.norm();
    const double k = len > 0 ? m.spring_k.col(sp).cwiseProduct(d / len).norm() : m.spring_k(0, sp);
    const double ext = len - m.rest_length[sp];
    e.spring += 0.5 * k * ext * ext;
  }
  return e;
}

bool SettledAt(const MsmState& s, double v_tol) {
  double vmax2 = 0;
  for (Eigen::Index i = 0; i < s.v.cols(); ++i) vmax2 = std::max(vmax2, s.v.col(i).squaredNorm());
  return vmax2 < v_tol * v_tol;
}

uint64_t HashState(const MsmState& s) {
  uint64_t h = 1469598103934665603ull;
  auto mix = [&h](const void* data, size_t bytes) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < bytes; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
  };
  mix(&s.t, sizeof s.t);
  mix(s.x.data(), sizeof(double) * s.x.size());
  mix(s.v.data(), sizeof(double) * s.v.size());
  return h;
}

}  // namespace softservo
