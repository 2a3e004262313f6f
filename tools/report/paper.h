// The paper's numbers and words that the report compares against: Table I and Fig. 7 of
// "Indirect Positioning of a 3D Point on a Soft Object Using RGB-D Visual Servoing and a
// Mass-Spring Model" (/work/shared/paper/indirect-positioning-msm.txt, Section IV),
// transcribed in paper.cc. Data only.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "tools/report/records.h"

namespace softservo::report {

// One entry of the paper's Table I.
struct PaperEntry {
  std::string case_name;         // "S-N", ...
  std::string initial_error_mm;  // as printed, e.g. "(15,10,-5)"
  std::string controller;        // "pa" (the proposed approach) or "pid" (the simple PID)
  std::string final_error_text;  // as printed: "0.7" or "Diverged"
  std::optional<double> final_error_mm;  // none when the paper says Diverged
  std::string max_force_text;    // as printed: "2" or "> 33"
  double max_force_n = kNaN;     // the number printed (a lower bound when max_force_text starts with ">")
};
const std::vector<PaperEntry>& PaperTable1();
// The paper's entry for (case, controller), or nullptr (no Jacobian baseline in the paper).
const PaperEntry* FindPaperEntry(const std::string& case_name, const std::string& controller);
// What Section IV says besides Table I that a reader compares against.
const char* PaperTable1Text();

// Fig. 7: one controller configuration on an L-F case, in the paper's words (no numbers).
struct Fig7Paper {
  const char* config;
  const char* colour;
  const char* what;
  const char* paper_says;
};
const std::vector<Fig7Paper>& PaperFig7();
const Fig7Paper* FindFig7(const std::string& config);

// Table I's rows and columns in the paper's order: the four cases; PA, PID (and the
// model-free Jacobian baseline softservo adds).
const std::vector<std::string>& PaperCases();
const std::vector<std::string>& PaperControllers();

// "PA", "PID", "Jacobian (model-free)", else the controller's name.
std::string ControllerTitle(const std::string& controller);

}  // namespace softservo::report
