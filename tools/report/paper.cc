#include "tools/report/paper.h"

#include "core/loop/closed_loop.h"

namespace softservo::report {
namespace {

// Table I of "Indirect Positioning of a 3D Point on a Soft Object Using RGB-D Visual
// Servoing and a Mass-Spring Model" (/work/shared/paper/indirect-positioning-msm.txt,
// Section IV, "TABLE I: PA versus a simple PID for different experiments with different
// initial errors, in terms of final average error ||e_bar|| and the maximal norm of the
// measured force max ||F|| (N)"), transcribed exactly. The paper reports, per case, the
// initial error (mm) and, for the proposed approach (PA) and the simple PID only, the
// final average error (mm) and the maximal force (N). It does not report the number of
// runs ("many experiments have been done for each case"), any spread, a convergence
// rate or a time to 1 mm, and it has no model-free Jacobian baseline.
const std::vector<PaperEntry> kPaperTable1 = {
    {"S-N", "(15,10,-5)", "pa", "0.7", 0.7, "2", 2.0},
    {"S-N", "(15,10,-5)", "pid", "0.7", 0.7, "4", 4.0},
    {"S-F", "(10,10,0)", "pa", "0.9", 0.9, "5", 5.0},
    {"S-F", "(10,10,0)", "pid", "Diverged", std::nullopt, "> 33", 33.0},
    {"L-N", "(35,-30,10)", "pa", "0.9", 0.9, "10", 10.0},
    {"L-N", "(35,-30,10)", "pid", "0.9", 0.9, "12.25", 12.25},
    {"L-F", "(35,-30,10)", "pa", "1.1", 1.1, "13", 13.0},
    {"L-F", "(35,-30,10)", "pid", "Diverged", std::nullopt, "> 30", 30.0},
};

// What Section IV says besides Table I that a reader compares against (same file).
constexpr const char* kPaperTable1Text =
    "The paper (Section IV) ran these cases on the real robot (Viper 850, RGB-D camera). "
    "It reports only the final average error and the maximal force of PA and of the simple "
    "PID per case (below, as printed); it does not give the number of runs, their spread, a "
    "convergence rate or a time to 1 mm, and it has no model-free Jacobian baseline. Its text "
    "adds: \"when the manipulated point is near the feature point, the proposed method and the "
    "PID converge similarly\"; \"for the other cases, our method ensures the convergence of the "
    "error norm while it is not the case for the simple PID\"; PA applies \"sometimes half and "
    "sometimes quarter\" of the PID's force; in the L-F example of Fig. 5 (initial error about "
    "55 mm) PA \"reached [the desired position] in about 12 seconds\" and the PID error "
    "\"initially decreased and then diverged\". Convergence is taken as an error norm "
    "within 1 mm (the depth noise is about 2 mm).";

// Fig. 7 (Section IV): five controller configurations on an L-F case. The paper gives
// the curves only (no numbers); these are its words for each curve, with its colour.
const std::vector<Fig7Paper> kFig7Paper = {
    {"pid", "red", "simple PID", "the error oscillates around a local minimum, then a divergence occurs"},
    {"pa", "blue", "PA, identified model parameters", "the error converges with a nice exponential decrease"},
    {"pa-2k-halfD", "green", "PA, stiffness doubled and damping halved",
     "the error norm converged to zero, but with some perturbations in the exponential decrease"},
    {"pa-6k", "black", "PA, stiffness multiplied by 6", "the system failed in a local minimum"},
    {"pa-2059", "cyan", "PA, 2059-node mesh instead of 7103",
     "such reduction induces perturbations (but no divergence), while the error still converges"},
};

const std::vector<std::string> kCases = {"S-N", "S-F", "L-N", "L-F"};
// the loop's names of these laws (core/loop/closed_loop.h's kControllerNames)
const std::vector<std::string> kControllers = {ControllerName(ControllerKind::kPa), ControllerName(ControllerKind::kPid),
                                               ControllerName(ControllerKind::kJacobian)};

}  // namespace

const std::vector<PaperEntry>& PaperTable1() { return kPaperTable1; }

const PaperEntry* FindPaperEntry(const std::string& case_name, const std::string& controller) {
  for (const auto& e : kPaperTable1)
    if (e.case_name == case_name && e.controller == controller) return &e;
  return nullptr;
}

const char* PaperTable1Text() { return kPaperTable1Text; }

const std::vector<Fig7Paper>& PaperFig7() { return kFig7Paper; }

const Fig7Paper* FindFig7(const std::string& config) {
  for (const auto& f : kFig7Paper)
    if (config == f.config) return &f;
  return nullptr;
}

const std::vector<std::string>& PaperCases() { return kCases; }
const std::vector<std::string>& PaperControllers() { return kControllers; }

std::string ControllerTitle(const std::string& c) {
  if (c == "pa") return "PA";
  if (c == "pid") return "PID";
  if (c == "jacobian") return "Jacobian (model-free)";
  return c;
}

}  // namespace softservo::report
