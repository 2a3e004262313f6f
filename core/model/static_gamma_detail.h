// Internal to core/model (and its tests and benches): the plain form of the static gamma
// solve.
#pragma once

#include "core/model/static_gamma.h"

namespace softservo {

namespace detail {
// The same CG with the plain spring pass (an Eigen 3x3 product per spring and column),
// which SolveStaticGammaCg runs without AVX2: the reference its lane pass is tested
// against, bit for bit.
bool SolveStaticGammaCgPlain(const MsmModel& model, const Eigen::Matrix3Xd& x, StaticGammaSolver& solver,
                             double tol, int max_iter, int threads);
}  // namespace detail

}  // namespace softservo
