// C++17 test of include/tpcn.hpp over the real static library (-ltpcn -lm).
//
// usage: test_api_cpp MODEL.tpcn SCENES.txt OUT.txt OUT_INT8.txt OUT_INT8_SMALL.txt
//
// One tpcn::engine in static storage (tpcn::storage) predicts every fixture scene, added instance by instance
// through the wrapper; the results are printed from the wrapper's views (OUT.txt, compared bit for bit with the
// Rust API by ffi_tests/tests/c_api.rs). The same for the int8 kinds (tpcn::int8_storage,
// tpcn::int8_small_storage: OUT_INT8.txt, OUT_INT8_SMALL.txt; a scene a kind cannot hold is a `rejected` line).
// Also: result<> and exceptions on errors, RAII release, moves, the kinds' sizes and bad kinds.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "common.h"
#include "tpcn.hpp"

static tpcn::storage g_mem;
static tpcn::storage g_mem2;
static tpcn::int8_storage g_int8;
static tpcn::int8_small_storage g_small;

static void print(FILE *out, int64_t id, const tpcn::prediction &p, bool has_prob) {
    print_counters(out, id, p.size(), &p.counters());
    for (std::size_t i = 0; i < p.size(); i++) {
        tpcn::agent a = p[i];
        CHECK(a.disp().size() == a.modes() && a.world().size() == a.modes() * TPCN_HORIZON * 2);
        CHECK(a.prob().size() == a.modes() && a.prob().data() == a.view().prob);
        double sum = 0.0;
        bool in_range = true;
        for (float q : a.prob()) {
            sum += q;
            in_range = in_range && (has_prob ? q > 0.0f && q <= 1.0f : q == 0.0f);
        }
        CHECK(in_range && (has_prob ? std::fabs(sum - 1.0) < 1e-5 : sum == 0.0));
        CHECK(a.trajectory(0).data() == a.world().data() && a.trajectory(0).size() == TPCN_HORIZON * 2);
        CHECK(a.at(0, TPCN_HORIZON - 1).x == a.world()[TPCN_HORIZON * 2 - 2]);
        float prev = -INFINITY;
        for (float d : a.disp()) {
            CHECK(d >= prev);
            prev = d;
        }
        print_agent(out, a.track(), a.instance(), static_cast<uint32_t>(a.modes()), a.disp().data(), a.prob().data(),
                    a.world().data());
    }
}

static void test_errors(const unsigned char *model, std::size_t len) {
    // create: statuses through result<>, and value() throwing tpcn::error
    auto small = tpcn::engine::create(g_mem2.bytes, 1000, model, len);
    CHECK(!small && small.status() == TPCN_STATUS_MEMORY_TOO_SMALL);
    CHECK(std::strcmp(small.message(), "engine memory is smaller than tpcn_engine_size_of(kind)") == 0);
    bool thrown = false;
    try {
        (void)tpcn::engine::create(g_mem2.bytes + 1, sizeof g_mem2.bytes - 1, model, len).value();
    } catch (const tpcn::error &e) {
        thrown = e.status() == TPCN_STATUS_MISALIGNED && std::strcmp(e.what(), tpcn::message(e.status())) == 0;
    }
    CHECK(thrown);
    auto corrupt = tpcn::engine::create(g_mem2, model, len - 3);
    CHECK(corrupt.status() == TPCN_STATUS_MODEL_LENGTH);

    // RAII: the engine is released at the end of its scope; the C handle is then rejected
    tpcn_engine *raw = nullptr;
    {
        tpcn::engine e = tpcn::engine::create(g_mem2, model, len).value();
        CHECK(e.valid());
        raw = e.handle();
        double x[2] = {0.0, 1.0}, y[2] = {0.0, 0.0};
        int32_t f[2] = {18, 19};
        auto first = e.add(tpcn::kind::target, 5, x, y, f, 2);
        CHECK(first.ok() && *first == 0);
        auto second = e.add(tpcn::kind::target, 6, x, y, f, 2);
        CHECK(second.status() == TPCN_STATUS_SCENE_TWO_TARGETS);
        tpcn_error_info info = e.last_error();
        CHECK(info.status == TPCN_STATUS_SCENE_TWO_TARGETS && info.instance == 1);
        auto p = e.predict();
        CHECK(p.ok() && p->size() == 1 && p->target().track() == 5);
        auto copy = p->copy(0);
        CHECK(copy.ok() && copy->track == 5 && copy->world[0][0][0] == p->target().at(0, 0).x);
        CHECK(std::memcmp(copy->prob, p->target().prob().data(), p->target().modes() * sizeof(float)) == 0);
        CHECK(p->copy(1).status() == TPCN_STATUS_INDEX_OUT_OF_RANGE);
        CHECK(p->target().world()[0] == p->target().at(0, 0).x);
        // a move leaves the source empty: calls on it are errors, not crashes
        tpcn::engine moved = std::move(e);
        CHECK(moved.valid() && !e.valid());
        CHECK(e.clear().status() == TPCN_STATUS_NULL_POINTER);
        CHECK(e.predict().status() == TPCN_STATUS_NULL_POINTER);
        CHECK(e.last_error().status == TPCN_STATUS_NULL_POINTER);
        CHECK(e.has_probabilities().status() == TPCN_STATUS_NULL_POINTER);
        CHECK(moved.clear().ok());
        CHECK(moved.predict().status() == TPCN_STATUS_SCENE_NO_TARGET);
        bool threw = false;
        try {
            moved.predict().value();
        } catch (const tpcn::error &err) {
            threw = err.status() == TPCN_STATUS_SCENE_NO_TARGET;
        }
        CHECK(threw);
    }
    size_t n = 0;
    CHECK(tpcn_scene_count(raw, &n, nullptr) == TPCN_STATUS_NOT_INITIALIZED);
}

// Adds a scene instance by instance; the first failing status.
static tpcn_status add_all(tpcn::engine &engine, const test_scene &sc) {
    if (!engine.clear()) return TPCN_STATUS_NOT_INITIALIZED;
    std::size_t start = 0;
    for (std::size_t k = 0; k < sc.n_instances; k++) {
        auto index = engine.add(static_cast<tpcn::kind>(sc.kinds[k]), sc.tracks[k], sc.x + start, sc.y + start,
                                sc.frames + start, sc.lengths[k]);
        if (!index) return index.status();
        CHECK(*index == k);
        start += sc.lengths[k];
    }
    return TPCN_STATUS_OK;
}

// The kinds: sizes (storage types, the library, kind_info agree), bad kinds, and each int8 kind predicts every
// scene into its file.
template <tpcn::engine_kind K>
static void run_kind(tpcn::basic_storage<K> &mem, const unsigned char *model, std::size_t len,
                     const test_scenes &scenes, const char *path, bool has_prob) {
    CHECK(tpcn::size_of(K) == sizeof mem && tpcn::align_of(K) == alignof(tpcn::basic_storage<K>));
    auto ki = tpcn::kind_info(K);
    CHECK(ki.ok() && ki->size == sizeof mem && ki->kind == static_cast<tpcn_engine_kind>(K));
    FILE *out = std::fopen(path, "w");
    CHECK(out != nullptr);
    if (!out) return;
    {
        auto created = tpcn::engine::create(mem, model, len);
        if (created.status() == TPCN_STATUS_MODEL_ACTIVATION_BITS) {
            // the small kind (8-bit activation words) and a 12-bit model
            for (std::size_t i = 0; i < scenes.n; i++)
                std::fprintf(out, "scene %" PRId64 " rejected at init\n", scenes.scenes[i].id);
            std::fclose(out);
            return;
        }
        CHECK(created.ok());
        if (!created) {
            std::fclose(out);
            return;
        }
        tpcn::engine engine = std::move(created).value();
        auto kind = engine.kind_of();
        CHECK(kind.ok() && *kind == K);
        auto info = engine.info();
        CHECK(info.ok() && info->scene_max_points == ki->scene_max_points && info->max_agents == ki->max_agents);
        for (std::size_t i = 0; i < scenes.n; i++) {
            const test_scene &sc = scenes.scenes[i];
            if (add_all(engine, sc) != TPCN_STATUS_OK) {
                std::fprintf(out, "scene %" PRId64 " rejected at scene_set\n", sc.id);
                continue;
            }
            auto p = engine.predict();
            if (!p) {
                std::fprintf(out, "scene %" PRId64 " rejected at predict\n", sc.id);
                continue;
            }
            print(out, sc.id, *p, has_prob);
        }
    }
    std::fclose(out);
}

static void test_bad_kinds(const unsigned char *model, std::size_t len) {
    const auto bad = static_cast<tpcn::engine_kind>(7);
    CHECK(tpcn::size_of(bad) == 0 && tpcn::align_of(bad) == 0);
    CHECK(tpcn::kind_info(bad).status() == TPCN_STATUS_INVALID_ENGINE_KIND);
    auto e = tpcn::engine::create(bad, g_small.bytes, sizeof g_small.bytes, model, len);
    CHECK(e.status() == TPCN_STATUS_INVALID_ENGINE_KIND);
    // an int8 kind's storage too small for the all-precision kind
    auto any = tpcn::engine::create(tpcn::engine_kind::any, g_small.bytes, sizeof g_small.bytes, model, len);
    CHECK(any.status() == TPCN_STATUS_MEMORY_TOO_SMALL);
}

int main(int argc, char **argv) {
    if (argc != 6) {
        std::fprintf(stderr, "usage: %s MODEL.tpcn SCENES.txt OUT.txt OUT_INT8.txt OUT_INT8_SMALL.txt\n", argv[0]);
        return 2;
    }
    std::size_t len = 0;
    unsigned char *model = read_file(argv[1], &len);
    test_scenes scenes;
    if (!model || read_scenes(argv[2], &scenes) != 0) return 2;
    FILE *out = std::fopen(argv[3], "w");
    if (!out) return 2;

    test_errors(model, len);
    test_bad_kinds(model, len);

    auto created = tpcn::engine::create(g_mem, model, len);
    CHECK(created.ok());
    if (!created) return 1;
    tpcn::engine engine = std::move(created).value();
    auto has_prob = engine.has_probabilities();
    CHECK(has_prob.ok());
    for (std::size_t i = 0; i < scenes.n; i++) {
        const test_scene &sc = scenes.scenes[i];
        CHECK(engine.clear().ok());
        std::size_t start = 0;
        for (std::size_t k = 0; k < sc.n_instances; k++) {
            auto index = engine.add(static_cast<tpcn::kind>(sc.kinds[k]), sc.tracks[k], sc.x + start, sc.y + start,
                                    sc.frames + start, sc.lengths[k]);
            CHECK(index.ok() && *index == k);
            start += sc.lengths[k];
        }
        auto p = engine.predict();
        CHECK(p.ok());
        if (p) print(out, sc.id, *p, has_prob.ok() && *has_prob);
    }
    std::fclose(out);
    run_kind(g_int8, model, len, scenes, argv[4], has_prob.ok() && *has_prob);
    run_kind(g_small, model, len, scenes, argv[5], has_prob.ok() && *has_prob);
    std::free(model);
    free_scenes(&scenes);
    std::printf("cpp_api: %d passed, %d failed\n", g_passed, g_failed);
    return g_failed == 0 ? 0 : 1;
}
