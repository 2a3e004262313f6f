// One name table per enum (docs/architecture.md#names): an enum's names are written once,
// as a constexpr array of {value, name} beside the enum, in declaration order; parsing,
// printing, the scenario key table's choices (scenario/scenario_keys.cc) and the docs' lists
// all read it. Beside each table:
//   static_assert(NamesEveryValue(kThingNames));
// fails to compile when a value has no name (or two), when the table is out of the enum's
// order, or when a name is empty or repeated.
//
// For enums whose values are 0, 1, ..., n-1 (no explicit gaps). Header-only, no I/O.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace softservo {

template <class Enum>
struct EnumName {
  Enum value;
  const char* name;
};

namespace enum_names_detail {

// True when V is one of Enum's named enumerators. GCC and Clang print a template's
// arguments in __PRETTY_FUNCTION__: a named enumerator as "V = ns::Enum::kName", any
// other value as a cast, "V = (ns::Enum)7" (the technique of magic_enum).
template <auto V>
constexpr bool IsEnumerator() {
  constexpr std::string_view f = __PRETTY_FUNCTION__;
  constexpr std::size_t at = f.find("V = ");
  static_assert(at != std::string_view::npos, "IsEnumerator: unexpected __PRETTY_FUNCTION__ format");
  return f[at + 4] != '(';
}

template <class Enum, std::size_t... I>
constexpr std::size_t CountFromZero(std::index_sequence<I...>) {
  std::size_t count = 0;
  bool contiguous = true;
  ((contiguous = contiguous && IsEnumerator<static_cast<Enum>(I)>(), count += contiguous ? 1 : 0), ...);
  return count;
}

constexpr bool SameText(const char* a, const char* b) {
  while (*a && *a == *b) ++a, ++b;
  return *a == *b;
}

}  // namespace enum_names_detail

// The number of Enum's enumerators 0, 1, 2, ... (the first value without an enumerator
// ends the count; at most 64).
template <class Enum>
constexpr std::size_t EnumeratorCount() {
  return enum_names_detail::CountFromZero<Enum>(std::make_index_sequence<64>{});
}

// True when `table` names every value of Enum once, in declaration order (table[i].value
// == Enum(i)), each with a non-empty name of its own.
template <class Enum, std::size_t N>
constexpr bool NamesEveryValue(const EnumName<Enum> (&table)[N]) {
  if (N != EnumeratorCount<Enum>()) return false;
  for (std::size_t i = 0; i < N; ++i) {
    if (table[i].value != static_cast<Enum>(i) || table[i].name == nullptr || table[i].name[0] == '\0') return false;
    for (std::size_t j = 0; j < i; ++j)
      if (enum_names_detail::SameText(table[i].name, table[j].name)) return false;
  }
  return true;
}

// The name of `value` ("?" for a value outside the table).
template <class Enum, std::size_t N>
constexpr const char* NameOf(const EnumName<Enum> (&table)[N], Enum value) {
  const auto i = static_cast<std::size_t>(value);
  return i < N ? table[i].name : "?";
}

// The value named `name`; empty for a name not in the table.
template <class Enum, std::size_t N>
constexpr std::optional<Enum> ValueNamed(const EnumName<Enum> (&table)[N], std::string_view name) {
  for (const auto& entry : table)
    if (name == entry.name) return entry.value;
  return std::nullopt;
}

// Every name, in the table's order.
template <class Enum, std::size_t N>
std::vector<std::string> NamesOf(const EnumName<Enum> (&table)[N]) {
  std::vector<std::string> names;
  for (const auto& entry : table) names.emplace_back(entry.name);
  return names;
}

// The names joined: "a, b, c" (separator ", "), or "a, b or c" with last = " or ".
template <class Enum, std::size_t N>
std::string NameList(const EnumName<Enum> (&table)[N], std::string_view last = ", ") {
  std::string out;
  for (std::size_t i = 0; i < N; ++i) {
    if (i > 0) out += i + 1 == N ? last : std::string_view(", ");
    out += table[i].name;
  }
  return out;
}

}  // namespace softservo
