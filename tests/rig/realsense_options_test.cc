// What `rig --camera realsense` asks of a D435, checked without the device
// (rig/realsense_options.h): the rates offered for depth and colour together at each size
// (the datasheet's tables; 90 Hz is depth-only), every bad option refused with what was
// expected and what came, the presets in rs2_rs400_visual_preset's order; and the frame
// timing's counts from stamps: on time, early (a repeated stamp included), late with the
// frames its gap skipped, at the stated tolerance's edges.
#include "rig/realsense_options.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace softservo::rig {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;

TEST(D435Rates, DepthAndColourTogether) {
  EXPECT_THAT(D435Rates(640, 480), ElementsAre(6, 15, 30, 60));
  EXPECT_THAT(D435Rates(848, 480), ElementsAre(6, 15, 30, 60));
  EXPECT_THAT(D435Rates(424, 240), ElementsAre(6, 15, 30, 60));
  EXPECT_THAT(D435Rates(1280, 720), ElementsAre(6, 15, 30));
  EXPECT_TRUE(D435Rates(1920, 1080).empty()) << "colour only";
  EXPECT_TRUE(D435Rates(480, 270).empty()) << "depth only";
  EXPECT_TRUE(D435Rates(641, 480).empty());
  EXPECT_TRUE(D435Rates(960, 540).empty()) << "colour only";
  EXPECT_TRUE(D435Rates(320, 240).empty()) << "colour only";
}

TEST(CheckRealSenseOptions, TheDefaultsPass) { EXPECT_EQ(CheckRealSenseOptions(RealSenseOptions{}), ""); }

TEST(CheckRealSenseOptions, ARateTheSizeDoesNotOfferListsTheValidOnes) {
  RealSenseOptions o;
  o.fps = 25;
  o.rate_source = "/frame_rate_hz = 25";
  EXPECT_EQ(CheckRealSenseOptions(o),
            "realsense: /frame_rate_hz = 25: a D435 streams depth and colour at 640x480 px at 6, 15, 30, 60 Hz, got 25 Hz");
  o.fps = 90;  // depth alone would
  EXPECT_THAT(CheckRealSenseOptions(o), HasSubstr("at 6, 15, 30, 60 Hz, got 90 Hz"));
  o.width = 1280, o.height = 720, o.fps = 60;
  EXPECT_THAT(CheckRealSenseOptions(o), HasSubstr("at 1280x720 px at 6, 15, 30 Hz, got 60 Hz"));
  o.fps = 0;  // (WholeRateHz of a fractional rate)
  EXPECT_THAT(CheckRealSenseOptions(o), HasSubstr("got a rate that is not a whole number of Hz"));
}

TEST(CheckRealSenseOptions, EveryProblemAtOnce) {
  RealSenseOptions o;
  o.width = 800, o.height = 600;
  o.preset = "High Accuracy";
  o.warmup_frames = -1;
  o.serial = "84;rm";
  const std::string e = CheckRealSenseOptions(o);
  EXPECT_THAT(e, HasSubstr("a D435 streams depth and colour together at 1280x720, 848x480, 640x480, 640x360, 424x240 "
                           "px, got 800x600"));
  EXPECT_THAT(e, HasSubstr("--realsense-preset: expected one of custom, default, hand, high-accuracy, high-density, "
                           "medium-density (a D435's: librealsense applies remove-ir-pattern on a D415 or D460 only), got 'High Accuracy'"));
  EXPECT_THAT(e, HasSubstr("--realsense-warmup: expected 0 to 300 frames, got -1"));
  EXPECT_THAT(e, HasSubstr("--realsense-serial: expected the device's serial number"));
  EXPECT_THAT(e, HasSubstr("got '84;rm'"));
  o = RealSenseOptions{};
  o.serial = "819612070593";
  o.preset = "high-accuracy";
  o.warmup_frames = 0;
  EXPECT_EQ(CheckRealSenseOptions(o), "");
  o.preset = "remove-ir-pattern";  // (librealsense refuses it on a D435)
  EXPECT_THAT(CheckRealSenseOptions(o), HasSubstr("got 'remove-ir-pattern'"));
}

TEST(RealSensePresets, InTheEnumsOrder) {
  EXPECT_EQ(RealSensePresetValue("custom"), 0);
  EXPECT_EQ(RealSensePresetValue("default"), 1);
  EXPECT_EQ(RealSensePresetValue("high-accuracy"), 3);
  EXPECT_EQ(RealSensePresetValue("remove-ir-pattern"), 6);
  EXPECT_EQ(RealSensePresetValue("short-range"), -1);  // (an SR300 preset)
  EXPECT_EQ(RealSensePresetNames().size(), 7u);
  EXPECT_TRUE(D435TakesPreset("medium-density"));
  EXPECT_FALSE(D435TakesPreset("remove-ir-pattern"));
  EXPECT_FALSE(D435TakesPreset("short-range"));
}

TEST(WholeRateHz, OnlyWholeRates) {
  EXPECT_EQ(WholeRateHz(30), 30);
  EXPECT_EQ(WholeRateHz(1.0 / (1.0 / 30.0)), 30);
  EXPECT_EQ(WholeRateHz(29.97), 0);
  EXPECT_EQ(WholeRateHz(0.5), 0);
}

TEST(FrameTiming, CountsEarlyLateAndMissedAtTheStatedTolerance) {
  FrameTiming t(30);  // period 33.33 ms, tolerance 25 %: on time within [25, 41.67] ms
  EXPECT_EQ(t.tolerance(), 0.25);
  const double p = 1.0 / 30;
  double stamp = 100.0;
  EXPECT_EQ(t.Add(stamp), 0);  // the first: no interval
  EXPECT_EQ(t.Add(stamp += p), 0);
  EXPECT_EQ(t.Add(stamp += 1.24 * p), 0);   // inside the tolerance
  EXPECT_EQ(t.Add(stamp += 0.76 * p), 0);
  EXPECT_EQ(t.Add(stamp += 1.26 * p), 1);   // late
  EXPECT_EQ(t.Add(stamp += 0.74 * p), -1);  // early
  EXPECT_EQ(t.Add(stamp += 3 * p), 1);      // late: two frames missed
  EXPECT_EQ(t.Add(stamp), -1);              // the same stamp again: early
  EXPECT_EQ(t.Add(stamp -= 0.5 * p), -1);   // backward
  const FrameTimingCounts& c = t.counts();
  EXPECT_EQ(c.frames, 9);
  EXPECT_EQ(c.early, 3);
  EXPECT_EQ(c.late, 2);
  EXPECT_EQ(c.missed, 2);
  EXPECT_NEAR(c.min_interval_s, -0.5 * p, 1e-12);
  EXPECT_NEAR(c.max_interval_s, 3 * p, 1e-12);
}

TEST(FrameTiming, ABadRateOrToleranceIsRefused) {
  EXPECT_THROW(FrameTiming(0), std::invalid_argument);
  EXPECT_THROW(FrameTiming(30, 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace softservo::rig
