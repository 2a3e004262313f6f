// The name tables of core/util/enum_names.h: the compile-time check that every value has
// a name (it must reject a table with a value missing, out of order or named twice), and
// the lookups that parsing and printing use.
#include "core/util/enum_names.h"

#include <gtest/gtest.h>

#include <cstdint>

namespace softservo {
namespace {

enum class Colour { kRed, kGreen, kBlue };
enum class Small : uint8_t { kA = 0, kB = 1 };
enum class Gapped { kA = 0, kC = 2 };
struct Holder {
  enum class Mode { kOne, kTwo } mode;
};

inline constexpr EnumName<Colour> kColourNames[] = {{Colour::kRed, "red"}, {Colour::kGreen, "green"}, {Colour::kBlue, "blue"}};
inline constexpr EnumName<Colour> kMissing[] = {{Colour::kRed, "red"}, {Colour::kGreen, "green"}};
inline constexpr EnumName<Colour> kSwapped[] = {{Colour::kRed, "red"}, {Colour::kBlue, "blue"}, {Colour::kGreen, "green"}};
inline constexpr EnumName<Colour> kTwice[] = {{Colour::kRed, "red"}, {Colour::kGreen, "red"}, {Colour::kBlue, "blue"}};
inline constexpr EnumName<Colour> kEmpty[] = {{Colour::kRed, "red"}, {Colour::kGreen, ""}, {Colour::kBlue, "blue"}};

// the enumerators are counted from 0 up to the first value without one
static_assert(EnumeratorCount<Colour>() == 3);
static_assert(EnumeratorCount<Small>() == 2);
static_assert(EnumeratorCount<Gapped>() == 1);
static_assert(EnumeratorCount<Holder::Mode>() == 2);
static_assert(NamesEveryValue(kColourNames));
static_assert(!NamesEveryValue(kMissing));
static_assert(!NamesEveryValue(kSwapped));
static_assert(!NamesEveryValue(kTwice));
static_assert(!NamesEveryValue(kEmpty));

TEST(EnumNames, NameAndValueBothWays) {
  for (const auto& [value, name] : kColourNames) {
    EXPECT_STREQ(NameOf(kColourNames, value), name);
    EXPECT_EQ(ValueNamed(kColourNames, name), value);
  }
  EXPECT_STREQ(NameOf(kColourNames, static_cast<Colour>(7)), "?");
  EXPECT_FALSE(ValueNamed(kColourNames, "Red"));
  EXPECT_FALSE(ValueNamed(kColourNames, ""));
}

TEST(EnumNames, ListsInTableOrder) {
  EXPECT_EQ(NamesOf(kColourNames), (std::vector<std::string>{"red", "green", "blue"}));
  EXPECT_EQ(NameList(kColourNames), "red, green, blue");
  EXPECT_EQ(NameList(kColourNames, " or "), "red, green or blue");
}

}  // namespace
}  // namespace softservo
