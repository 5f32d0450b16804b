#pragma once
// Small text jobs every layer has: splitting lists and hashing bytes. One implementation each.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace racer {

// `text` cut at every `sep`, each field as it is (empty ones too): a CSV line's fields.
std::vector<std::string> split(std::string_view text, char sep);

// A list as users write it (`--models a, b`, SUMO's `value="a.rou.xml, b.rou.xml"`): the fields
// trimmed of spaces and tabs, empty ones dropped. (SUMO separates file lists by commas only: a
// space inside a name stays.)
std::vector<std::string> split_list(std::string_view text, char sep = ',');

// 64-bit FNV-1a of `bytes`, continued from `h` (chain calls to hash several pieces).
inline constexpr std::uint64_t kFnvOffset = 14695981039346656037ULL;  // 0xcbf29ce484222325
inline constexpr std::uint64_t kFnvPrime = 1099511628211ULL;
std::uint64_t fnv1a(std::string_view bytes, std::uint64_t h = kFnvOffset);

}  // namespace racer
