#include "rig/realsense_options.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <iterator>
#include <stdexcept>

namespace softservo::rig {
namespace {

struct StreamRates {
  int width, height;
  std::vector<int> rates;  // [Hz] ascending
};

// The D435's depth (Z16) and RGB camera's (RGB8) modes: rig/realsense_options.h's
// D435Rates says where they come from.
const std::vector<StreamRates>& DepthModes() {
  static const std::vector<StreamRates> modes = {
      {1280, 720, {6, 15, 30}},         {848, 480, {6, 15, 30, 60, 90}}, {640, 480, {6, 15, 30, 60, 90}},
      {640, 360, {6, 15, 30, 60, 90}},  {480, 270, {6, 15, 30, 60, 90}}, {424, 240, {6, 15, 30, 60, 90}}};
  return modes;
}
const std::vector<StreamRates>& ColourModes() {
  static const std::vector<StreamRates> modes = {
      {1920, 1080, {6, 15, 30}},   {1280, 720, {6, 15, 30}},     {960, 540, {6, 15, 30, 60}},
      {848, 480, {6, 15, 30, 60}}, {640, 480, {6, 15, 30, 60}}, {640, 360, {6, 15, 30, 60}},
      {424, 240, {6, 15, 30, 60}}, {320, 240, {6, 30, 60}},     {320, 180, {6, 30, 60}}};
  return modes;
}

const std::vector<int>* Find(const std::vector<StreamRates>& modes, int width, int height) {
  for (const StreamRates& m : modes)
    if (m.width == width && m.height == height) return &m.rates;
  return nullptr;
}

std::string Join(const std::vector<int>& values, const char* unit) {
  std::string out;
  for (size_t i = 0; i < values.size(); ++i) out += (i ? ", " : "") + std::to_string(values[i]);
  return out + unit;
}

}  // namespace

std::vector<int> D435Rates(int width, int height) {
  const std::vector<int>* depth = Find(DepthModes(), width, height);
  const std::vector<int>* colour = Find(ColourModes(), width, height);
  std::vector<int> both;
  if (!depth || !colour) return both;
  std::set_intersection(depth->begin(), depth->end(), colour->begin(), colour->end(), std::back_inserter(both));
  return both;
}

const std::vector<std::string>& RealSensePresetNames() {
  static const std::vector<std::string> names = {"custom",       "default",        "hand",
                                                 "high-accuracy", "high-density", "medium-density",
                                                 "remove-ir-pattern"};
  return names;
}

int RealSensePresetValue(const std::string& name) {
  const std::vector<std::string>& names = RealSensePresetNames();
  const auto it = std::find(names.begin(), names.end(), name);
  return it == names.end() ? -1 : static_cast<int>(it - names.begin());
}

bool D435TakesPreset(const std::string& name) {
  const int value = RealSensePresetValue(name);
  return value >= 0 && name != "remove-ir-pattern";
}

int WholeRateHz(double frame_rate_hz) {
  const double r = std::round(frame_rate_hz);
  return std::isfinite(frame_rate_hz) && std::abs(frame_rate_hz - r) <= 1e-9 && r >= 1 && r <= 1000
             ? static_cast<int>(r)
             : 0;
}

std::string CheckRealSenseOptions(const RealSenseOptions& o) {
  std::string errors;
  auto add = [&errors](const std::string& e) { errors += (errors.empty() ? "" : "; ") + e; };
  const std::vector<int> rates = D435Rates(o.width, o.height);
  if (rates.empty()) {
    std::string sizes;
    for (const StreamRates& m : DepthModes())
      if (!D435Rates(m.width, m.height).empty())
        sizes += (sizes.empty() ? "" : ", ") + std::to_string(m.width) + "x" + std::to_string(m.height);
    add("realsense: a D435 streams depth and colour together at " + sizes + " px, got " + std::to_string(o.width) +
        "x" + std::to_string(o.height));
  } else if (std::find(rates.begin(), rates.end(), o.fps) == rates.end()) {
    add("realsense: " + o.rate_source + ": a D435 streams depth and colour at " + std::to_string(o.width) + "x" +
        std::to_string(o.height) + " px at " + Join(rates, " Hz") + ", got " +
        (o.fps > 0 ? std::to_string(o.fps) + " Hz" : std::string("a rate that is not a whole number of Hz")));
  }
  if (!o.preset.empty() && !D435TakesPreset(o.preset)) {
    std::string names;
    for (const std::string& n : RealSensePresetNames())
      if (D435TakesPreset(n)) names += (names.empty() ? "" : ", ") + n;
    add("realsense: --realsense-preset: expected one of " + names + " (a D435's: librealsense applies remove-ir-pattern on a D415 or D460 only), got '" +
        o.preset + "'");
  }
  if (o.warmup_frames < 0 || o.warmup_frames > 300)
    add("realsense: --realsense-warmup: expected 0 to 300 frames, got " + std::to_string(o.warmup_frames));
  const bool serial_ok = o.serial.size() <= 32 && std::all_of(o.serial.begin(), o.serial.end(), [](char c) {
                           return std::isalnum(static_cast<unsigned char>(c)) != 0;
                         });
  if (!serial_ok)
    add("realsense: --realsense-serial: expected the device's serial number (1-32 letters or digits, as "
        "rs-enumerate-devices prints it), got '" + o.serial + "'");
  return errors;
}

FrameTiming::FrameTiming(double fps, double tolerance) : period_s_(1.0 / fps), tolerance_(tolerance) {
  if (!(fps > 0) || !(tolerance > 0 && tolerance < 1))
    throw std::invalid_argument("FrameTiming: expected fps > 0 and a tolerance in (0, 1), got " + std::to_string(fps) +
                                ", " + std::to_string(tolerance));
}

int FrameTiming::Add(double stamp_s) {
  ++counts_.frames;
  if (!have_previous_) {
    have_previous_ = true;
    previous_s_ = stamp_s;
    return 0;
  }
  const double interval = stamp_s - previous_s_;
  previous_s_ = stamp_s;
  const bool first_interval = counts_.frames == 2;
  counts_.min_interval_s = first_interval ? interval : std::min(counts_.min_interval_s, interval);
  counts_.max_interval_s = first_interval ? interval : std::max(counts_.max_interval_s, interval);
  if (interval < (1 - tolerance_) * period_s_) {
    ++counts_.early;
    return -1;
  }
  if (interval > (1 + tolerance_) * period_s_) {
    ++counts_.late;
    counts_.missed += std::max(0LL, std::llround(interval / period_s_) - 1);
    return 1;
  }
  return 0;
}

}  // namespace softservo::rig
