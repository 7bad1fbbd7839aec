#include "arrays.h"

#include <cmath>
#include <cstring>
#include <string>

namespace tandem::bindings {
namespace {

nb::object numpy() { return nb::module_::import_("numpy"); }

[[noreturn]] void fail(const std::string& message) { throw nb::value_error(message.c_str()); }

std::string text_of(nb::handle obj) { return nb::str(obj).c_str(); }
std::string shape_text(nb::handle arr) { return text_of(arr.attr("shape")); }
std::string dtype_text(nb::handle arr) { return text_of(arr.attr("dtype")); }

nb::object as_array(nb::handle obj, const char* name) {
    try {
        return numpy().attr("asarray")(obj);
    } catch (nb::python_error&) {
        fail(std::string(name) + " must be array-like");
    }
}

char dtype_kind(nb::handle arr) { return nb::cast<std::string>(arr.attr("dtype").attr("kind"))[0]; }

// Copies an array's elements, converted to `dtype` and C order (no copy when the input
// already is), into a vector.
template <class T>
std::vector<T> copy_as(nb::handle arr, const char* dtype, std::size_t expected) {
    nb::object converted = numpy().attr("ascontiguousarray")(arr, dtype);
    auto view = nb::cast<nb::ndarray<const T, nb::c_contig, nb::device::cpu>>(converted);
    if (view.size() != expected) fail("internal error: unexpected array size");
    return std::vector<T>(view.data(), view.data() + expected);
}

}  // namespace

namespace {

void check_float_kind(nb::handle arr, const char* name) {
    const char kind = dtype_kind(arr);
    if (kind != 'f' && kind != 'i' && kind != 'u') {
        fail(std::string(name) + " must hold floating-point numbers, got dtype " + dtype_text(arr));
    }
}

FloatView view_of(nb::handle arr, std::size_t rows) {
    FloatView view;
    view.owner = numpy().attr("ascontiguousarray")(arr, "float32");
    view.data = nb::cast<nb::ndarray<const float, nb::c_contig, nb::device::cpu>>(view.owner).data();
    view.rows = rows;
    return view;
}

}  // namespace

FloatView float_rows_view(nb::handle obj, const char* name, std::size_t cols) {
    nb::object arr = as_array(obj, name);
    const auto ndim = nb::cast<std::size_t>(arr.attr("ndim"));
    const auto shape = nb::cast<nb::tuple>(arr.attr("shape"));
    if (ndim != 2 || nb::cast<std::size_t>(shape[1]) != cols) {
        fail(std::string(name) + " must have shape (N, " + std::to_string(cols) + "), got " + shape_text(arr));
    }
    check_float_kind(arr, name);
    return view_of(arr, nb::cast<std::size_t>(shape[0]));
}

FloatView float_per_row_view(nb::handle obj, const char* name, std::size_t count) {
    FloatView view;
    if (nb::isinstance<nb::float_>(obj) || nb::isinstance<nb::int_>(obj)) {
        view.scalar = nb::cast<float>(obj);
        view.rows = count;
        return view;
    }
    nb::object arr = as_array(obj, name);
    const auto ndim = nb::cast<std::size_t>(arr.attr("ndim"));
    if (ndim == 0) {
        view.scalar = nb::cast<float>(arr.attr("item")());
        view.rows = count;
        return view;
    }
    const auto shape = nb::cast<nb::tuple>(arr.attr("shape"));
    if (ndim != 1 || nb::cast<std::size_t>(shape[0]) != count) {
        fail(std::string(name) + " must be a scalar or have shape (" + std::to_string(count) + ",), got " +
             shape_text(arr));
    }
    check_float_kind(arr, name);
    return view_of(arr, count);
}

std::vector<float> float_rows(nb::handle obj, const char* name, std::size_t cols, std::size_t& rows) {
    const FloatView view = float_rows_view(obj, name, cols);
    rows = view.rows;
    return std::vector<float>(view.data, view.data + rows * cols);
}

std::vector<float> float_per_row(nb::handle obj, const char* name, std::size_t count) {
    const FloatView view = float_per_row_view(obj, name, count);
    if (!view.data) return std::vector<float>(count, view.scalar);
    return std::vector<float>(view.data, view.data + count);
}

std::vector<std::uint32_t> index_rows(nb::handle obj, const char* name, std::size_t cols, std::size_t& rows,
                                      std::uint64_t limit, const char* limit_name) {
    nb::object arr = as_array(obj, name);
    const auto ndim = nb::cast<std::size_t>(arr.attr("ndim"));
    const auto shape = nb::cast<nb::tuple>(arr.attr("shape"));
    const bool flat_ok = cols == 1 && ndim == 1;
    if (!flat_ok && (ndim != 2 || nb::cast<std::size_t>(shape[1]) != cols)) {
        fail(std::string(name) + " must have shape (M, " + std::to_string(cols) + "), got " + shape_text(arr));
    }
    const char kind = dtype_kind(arr);
    if (kind != 'i' && kind != 'u') {
        fail(std::string(name) + " must hold integers, got dtype " + dtype_text(arr));
    }
    rows = nb::cast<std::size_t>(shape[0]);
    const std::size_t total = rows * cols;
    const std::vector<std::int64_t> values = copy_as<std::int64_t>(arr, "int64", total);
    std::vector<std::uint32_t> out(total);
    const std::int64_t* data = values.data();
    for (std::size_t i = 0; i < total; ++i) {
        if (data[i] < 0 || static_cast<std::uint64_t>(data[i]) >= limit) {
            fail(std::string(name) + " value " + std::to_string(data[i]) + " at row " + std::to_string(i / cols) +
                 " is out of range [0, " + std::to_string(limit) + ") (" + limit_name + ")");
        }
        out[i] = static_cast<std::uint32_t>(data[i]);
    }
    return out;
}

std::vector<std::uint8_t> bool_per_row(nb::handle obj, const char* name, std::size_t count) {
    nb::object arr = as_array(obj, name);
    const auto ndim = nb::cast<std::size_t>(arr.attr("ndim"));
    const auto shape = nb::cast<nb::tuple>(arr.attr("shape"));
    if (ndim != 1 || nb::cast<std::size_t>(shape[0]) != count) {
        fail(std::string(name) + " must have shape (" + std::to_string(count) + ",), got " + shape_text(arr));
    }
    // Booleans, or integers that are 0 or 1: a float such as 0.5 is not a flag (converted
    // to uint8 it would silently be 0), nor is 256 (which would wrap to 0).
    const char kind = dtype_kind(arr);
    if (kind != 'b' && kind != 'i' && kind != 'u') fail(std::string(name) + " must hold booleans, got " + shape_text(arr));
    if (kind != 'b') {
        const std::vector<std::int64_t> values = copy_as<std::int64_t>(arr, "int64", count);
        for (std::size_t i = 0; i < count; ++i) {
            if (values[i] != 0 && values[i] != 1) fail(std::string(name) + "[" + std::to_string(i) + "] must be 0 or 1");
        }
    }
    return copy_as<std::uint8_t>(arr, "uint8", count);
}

}  // namespace tandem::bindings
