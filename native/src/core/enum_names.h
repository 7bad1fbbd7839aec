// Parsing an enum from its name, for enums whose values are 0 .. count - 1 and which have
// a name function (tree_name, mode_name, strategy_name): the name table is the one the
// enum already has, so parsing and printing cannot drift apart.
#pragma once

#include <cstddef>
#include <optional>
#include <string>

namespace tandem {

// The value whose name is `name`, if any.
template <class Enum, class NameOf>
std::optional<Enum> enum_from_name(const std::string& name, std::size_t count, NameOf name_of) {
    for (std::size_t i = 0; i < count; ++i) {
        const auto value = static_cast<Enum>(i);
        if (name == name_of(value)) return value;
    }
    return std::nullopt;
}

// Every name, quoted and joined for an error message: "'a', 'b', 'c'" with last_joiner
// ", ", or "'a', 'b' or 'c'" with " or ".
template <class Enum, class NameOf>
std::string quoted_enum_names(std::size_t count, NameOf name_of, const char* last_joiner) {
    std::string names;
    for (std::size_t i = 0; i < count; ++i) {
        if (i > 0) names += i + 1 < count ? ", " : last_joiner;
        names += "'" + std::string(name_of(static_cast<Enum>(i))) + "'";
    }
    return names;
}

}  // namespace tandem
