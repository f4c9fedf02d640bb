// tpcn.hpp: a small header-only C++17 wrapper of the tpcn C API (include/tpcn.h). Reference: docs/C_API.md.
//
// - tpcn::engine: RAII owner of an engine of any kind (tpcn::engine_kind: any, int8, int8_small; docs/C_API.md
//   "Which engine") placed in caller memory (a tpcn::storage, tpcn::int8_storage or tpcn::int8_small_storage in
//   static storage, whose type picks the kind, or any buffer of tpcn::size_of(kind) bytes aligned to
//   tpcn::align_of(kind)); releases it (tpcn_engine_deinit) on destruction. Movable, not copyable. The memory and
//   the model blob must outlive it.
// - tpcn::result<T>: expected-style result (status + value); value() throws tpcn::error when exceptions are
//   enabled and aborts otherwise, so the wrapper works with -fno-exceptions too.
// - tpcn::span<T>, tpcn::agent, tpcn::prediction: non-owning views of the engine's outputs (no copy), valid until
//   the next predict() on the same engine or its destruction.
// The wrapper itself never allocates.
#ifndef TPCN_HPP
#define TPCN_HPP

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <utility>

#if defined(__cpp_exceptions) || defined(__EXCEPTIONS) || defined(_CPPUNWIND)
#define TPCN_HPP_EXCEPTIONS 1
#include <exception>
#endif

#include "tpcn.h"

namespace tpcn {

/// The static message of a status.
inline const char *message(tpcn_status s) noexcept { return tpcn_status_str(s); }

#if defined(TPCN_HPP_EXCEPTIONS)
/// The exception `result::value()` throws: carries the status; `what()` is its static message.
class error : public std::exception {
  public:
    explicit error(tpcn_status s) noexcept : status_(s) {}
    tpcn_status status() const noexcept { return status_; }
    const char *what() const noexcept override { return tpcn_status_str(status_); }

  private:
    tpcn_status status_;
};
#endif

namespace detail {
[[noreturn]] inline void fail(tpcn_status s) {
#if defined(TPCN_HPP_EXCEPTIONS)
    throw error(s);
#else
    (void)s;
    std::abort();
#endif
}
}  // namespace detail

/// A status and, on success, a value (T must be default-constructible and movable).
template <class T>
class result {
  public:
    result(tpcn_status s) noexcept : status_(s) {}  // NOLINT: implicit from an error status
    result(T v) noexcept : status_(TPCN_STATUS_OK), value_(std::move(v)) {}  // NOLINT: implicit from a value

    bool ok() const noexcept { return status_ == TPCN_STATUS_OK; }
    explicit operator bool() const noexcept { return ok(); }
    tpcn_status status() const noexcept { return status_; }
    const char *message() const noexcept { return tpcn_status_str(status_); }

    /// The value; throws tpcn::error (or aborts without exceptions) if there is none.
    T &value() & {
        if (!ok()) detail::fail(status_);
        return value_;
    }
    T &&value() && {
        if (!ok()) detail::fail(status_);
        return std::move(value_);
    }
    T &operator*() & noexcept { return value_; }
    T *operator->() noexcept { return &value_; }
    const T *operator->() const noexcept { return &value_; }

  private:
    tpcn_status status_;
    T value_{};
};

/// A status alone.
template <>
class result<void> {
  public:
    result(tpcn_status s) noexcept : status_(s) {}  // NOLINT: implicit from a status
    bool ok() const noexcept { return status_ == TPCN_STATUS_OK; }
    explicit operator bool() const noexcept { return ok(); }
    tpcn_status status() const noexcept { return status_; }
    const char *message() const noexcept { return tpcn_status_str(status_); }
    /// Throws tpcn::error (or aborts without exceptions) on failure.
    void value() const {
        if (!ok()) detail::fail(status_);
    }

  private:
    tpcn_status status_;
};

/// A non-owning view of `size()` contiguous values (std::span is C++20).
template <class T>
class span {
  public:
    constexpr span() noexcept = default;
    constexpr span(T *data, std::size_t size) noexcept : data_(data), size_(size) {}
    constexpr T *data() const noexcept { return data_; }
    constexpr std::size_t size() const noexcept { return size_; }
    constexpr bool empty() const noexcept { return size_ == 0; }
    constexpr T &operator[](std::size_t i) const noexcept { return data_[i]; }
    constexpr T *begin() const noexcept { return data_; }
    constexpr T *end() const noexcept { return data_ + size_; }

  private:
    T *data_ = nullptr;
    std::size_t size_ = 0;
};

/// Instance kinds.
enum class kind : std::uint32_t { target = TPCN_KIND_TARGET, agent = TPCN_KIND_AGENT, lane = TPCN_KIND_LANE };

/// A world position, m.
struct point {
    double x;
    double y;
};

/// Engine kinds (the `TPCN_ENGINE_*` values): `any` runs f32, f16 and int8 models; `int8` and `int8_small` run
/// int8 models only, in far less memory (docs/C_API.md, "Which engine").
enum class engine_kind : tpcn_engine_kind {
    any = TPCN_ENGINE_ANY,
    int8 = TPCN_ENGINE_INT8,
    int8_small = TPCN_ENGINE_INT8_SMALL,
};

/// The memory of engine kind `K`: size and alignment (the header's constants).
template <engine_kind K>
struct kind_traits;
template <>
struct kind_traits<engine_kind::any> {
    static constexpr std::size_t size = TPCN_ENGINE_SIZE;
    static constexpr std::size_t align = TPCN_ENGINE_ALIGN;
};
template <>
struct kind_traits<engine_kind::int8> {
    static constexpr std::size_t size = TPCN_INT8_ENGINE_SIZE;
    static constexpr std::size_t align = TPCN_INT8_ENGINE_ALIGN;
};
template <>
struct kind_traits<engine_kind::int8_small> {
    static constexpr std::size_t size = TPCN_INT8_SMALL_ENGINE_SIZE;
    static constexpr std::size_t align = TPCN_INT8_SMALL_ENGINE_ALIGN;
};

/// Memory for one engine of kind `K`, e.g. `static tpcn::int8_small_storage mem;` (.bss, no heap).
template <engine_kind K>
struct basic_storage {
    static constexpr engine_kind kind = K;
    alignas(kind_traits<K>::align) unsigned char bytes[kind_traits<K>::size];
};
/// Memory for an all-precision engine (engine_kind::any).
using storage = basic_storage<engine_kind::any>;
/// Memory for an int8 engine (engine_kind::int8).
using int8_storage = basic_storage<engine_kind::int8>;
/// Memory for a small int8 engine (engine_kind::int8_small).
using int8_small_storage = basic_storage<engine_kind::int8_small>;
static_assert(sizeof(storage) == TPCN_ENGINE_SIZE && alignof(storage) == TPCN_ENGINE_ALIGN, "storage");
static_assert(sizeof(int8_storage) == TPCN_INT8_ENGINE_SIZE && alignof(int8_storage) == TPCN_INT8_ENGINE_ALIGN,
              "int8_storage");
static_assert(sizeof(int8_small_storage) == TPCN_INT8_SMALL_ENGINE_SIZE &&
                  alignof(int8_small_storage) == TPCN_INT8_SMALL_ENGINE_ALIGN,
              "int8_small_storage");

/// Bytes of memory an engine of kind `k` needs (0 for a value that is no kind).
inline std::size_t size_of(engine_kind k) noexcept { return tpcn_engine_size_of(static_cast<tpcn_engine_kind>(k)); }
/// Alignment the memory of an engine of kind `k` needs (0 for a value that is no kind).
inline std::size_t align_of(engine_kind k) noexcept {
    return tpcn_engine_align_of(static_cast<tpcn_engine_kind>(k));
}
/// What kind `k` is: models it runs, memory, capacities (TPCN_STATUS_INVALID_ENGINE_KIND for no kind).
inline result<tpcn_engine_info> kind_info(engine_kind k) noexcept {
    tpcn_engine_info info{};
    tpcn_status s = tpcn_engine_kind_info(static_cast<tpcn_engine_kind>(k), &info);
    if (s != TPCN_STATUS_OK) return s;
    return info;
}

/// One forecast agent of a prediction (a view into the engine).
class agent {
  public:
    agent() noexcept = default;
    explicit agent(const tpcn_agent_view &v) noexcept : v_(v) {}
    std::int64_t track() const noexcept { return v_.track; }
    std::uint32_t instance() const noexcept { return v_.instance; }
    std::size_t modes() const noexcept { return v_.modes; }
    std::size_t horizon() const noexcept { return v_.horizon; }
    /// Predicted displacement per mode, ascending (mode 0 is the best).
    span<const float> disp() const noexcept { return {v_.disp, v_.modes}; }
    /// Probability per mode, in the order of disp() (sum 1; all 0 if the model has no mode scores:
    /// engine::has_probabilities()).
    span<const float> prob() const noexcept { return {v_.prob, v_.modes}; }
    /// Every trajectory, `modes() * horizon() * 2` doubles, `[mode][t][x, y]`.
    span<const double> world() const noexcept { return {v_.world, std::size_t{v_.modes} * v_.horizon * 2}; }
    /// Mode `k`'s trajectory, `horizon() * 2` doubles `[t][x, y]`.
    span<const double> trajectory(std::size_t k) const noexcept {
        return {v_.world + k * v_.horizon * 2, std::size_t{v_.horizon} * 2};
    }
    /// Mode `k` at future step `t` (0 = 0.1 s ahead).
    point at(std::size_t k, std::size_t t) const noexcept {
        const double *p = v_.world + (k * v_.horizon + t) * 2;
        return {p[0], p[1]};
    }
    /// The raw C view.
    const tpcn_agent_view &view() const noexcept { return v_; }

  private:
    tpcn_agent_view v_{};
};

/// The result of engine::predict(): agent 0 is the target. A view, valid until the next predict() on the engine.
class prediction {
  public:
    prediction() noexcept = default;
    prediction(tpcn_engine *e, std::size_t n, const tpcn_counters &c) noexcept : e_(e), n_(n), c_(c) {}
    std::size_t size() const noexcept { return n_; }
    const tpcn_counters &counters() const noexcept { return c_; }
    /// Agent `i` (an empty agent if `i >= size()`).
    agent operator[](std::size_t i) const noexcept {
        tpcn_agent_view v{};
        if (i < n_ && tpcn_result_agent(e_, i, &v) == TPCN_STATUS_OK) return agent(v);
        return agent();
    }
    agent target() const noexcept { return (*this)[0]; }
    /// A copy of agent `i` that stays valid after the next prediction.
    result<tpcn_forecast> copy(std::size_t i) const noexcept {
        tpcn_forecast f{};
        tpcn_status s = tpcn_result_copy(e_, i, &f);
        if (s != TPCN_STATUS_OK) return s;
        return f;
    }

  private:
    tpcn_engine *e_ = nullptr;
    std::size_t n_ = 0;
    tpcn_counters c_{};
};

/// An engine in caller memory (RAII: released on destruction; movable, not copyable).
class engine {
  public:
    engine() noexcept = default;
    ~engine() { reset(); }
    engine(const engine &) = delete;
    engine &operator=(const engine &) = delete;
    engine(engine &&o) noexcept : h_(o.h_) { o.h_ = nullptr; }
    engine &operator=(engine &&o) noexcept {
        if (this != &o) {
            reset();
            h_ = o.h_;
            o.h_ = nullptr;
        }
        return *this;
    }

    /// Places an engine of kind `k` in `mem` (`len` bytes, aligned to align_of(k)) for the blob `model`
    /// (validated, also that the kind runs its precision: TPCN_STATUS_MODEL_PRECISION; read in place for the
    /// engine's life).
    static result<engine> create(engine_kind k, void *mem, std::size_t len, const void *model,
                                 std::size_t model_len) noexcept {
        tpcn_engine *h = nullptr;
        tpcn_status s = tpcn_engine_init_kind(static_cast<tpcn_engine_kind>(k), mem, len, model, model_len, &h);
        if (s != TPCN_STATUS_OK) return s;
        return engine(h);
    }
    /// An all-precision engine (engine_kind::any) in `mem` (`len` bytes, aligned to TPCN_ENGINE_ALIGN).
    static result<engine> create(void *mem, std::size_t len, const void *model, std::size_t model_len) noexcept {
        return create(engine_kind::any, mem, len, model, model_len);
    }
    /// An engine of the storage's kind (tpcn::storage, tpcn::int8_storage, tpcn::int8_small_storage).
    template <engine_kind K>
    static result<engine> create(basic_storage<K> &mem, const void *model, std::size_t model_len) noexcept {
        return create(K, mem.bytes, sizeof mem.bytes, model, model_len);
    }

    /// True if this object holds an engine.
    bool valid() const noexcept { return h_ != nullptr; }
    /// The C handle (NULL if none).
    tpcn_engine *handle() const noexcept { return h_; }
    /// Releases the engine (the memory may then be reused).
    void reset() noexcept {
        if (h_) (void)tpcn_engine_deinit(h_);
        h_ = nullptr;
    }

    /// Empties the scene.
    result<void> clear() noexcept { return tpcn_scene_clear(h_); }
    /// Adds an instance of `n` points; returns its index.
    result<std::size_t> add(kind k, std::int64_t track, const double *x, const double *y, const std::int32_t *frame,
                            std::size_t n) noexcept {
        std::size_t index = 0;
        tpcn_status s = tpcn_scene_add(h_, static_cast<std::uint32_t>(k), track, x, y, frame, n, &index);
        if (s != TPCN_STATUS_OK) return s;
        return index;
    }
    /// Replaces the scene with flat arrays.
    result<void> set(const tpcn_scene_arrays &scene) noexcept { return tpcn_scene_set(h_, &scene); }
    /// Forecasts every agent of the scene.
    result<prediction> predict() noexcept {
        tpcn_status s = tpcn_predict(h_);
        if (s != TPCN_STATUS_OK) return s;
        std::size_t n = 0;
        tpcn_counters c{};
        if ((s = tpcn_result_count(h_, &n)) != TPCN_STATUS_OK) return s;
        if ((s = tpcn_result_counters(h_, &c)) != TPCN_STATUS_OK) return s;
        return prediction(h_, n, c);
    }
    /// Whether the model gives mode probabilities (agent::prob() sums to 1) or not (all 0).
    result<bool> has_probabilities() const noexcept {
        std::uint32_t has = 0;
        tpcn_status s = tpcn_engine_has_probabilities(h_, &has);
        if (s != TPCN_STATUS_OK) return s;
        return has != 0;
    }
    /// The engine's kind, memory and capacities.
    result<tpcn_engine_info> info() const noexcept {
        tpcn_engine_info i{};
        tpcn_status s = tpcn_engine_get_info(h_, &i);
        if (s != TPCN_STATUS_OK) return s;
        return i;
    }
    /// The engine's kind.
    result<engine_kind> kind_of() const noexcept {
        auto i = info();
        if (!i) return i.status();
        return static_cast<engine_kind>(i->kind);
    }
    /// Details of the last failed call (status TPCN_STATUS_NULL_POINTER if there is no engine).
    tpcn_error_info last_error() const noexcept {
        tpcn_error_info info{};
        tpcn_status s = tpcn_engine_last_error(h_, &info);
        if (s != TPCN_STATUS_OK) info.status = s;
        return info;
    }

  private:
    explicit engine(tpcn_engine *h) noexcept : h_(h) {}
    tpcn_engine *h_ = nullptr;
};

}  // namespace tpcn

#endif  // TPCN_HPP
