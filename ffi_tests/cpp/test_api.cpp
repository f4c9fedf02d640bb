// C++17 test of include/tpcn.hpp over the real static library (-ltpcn -lm).
//
// usage: test_api_cpp MODEL.tpcn SCENES.txt OUT.txt
//
// One tpcn::engine in static storage (tpcn::storage) predicts every fixture scene, added instance by instance
// through the wrapper; the results are printed from the wrapper's views (OUT.txt, compared bit for bit with the
// Rust API by ffi_tests/tests/c_api.rs). Also: result<> and exceptions on errors, RAII release, moves.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "common.h"
#include "tpcn.hpp"

static tpcn::storage g_mem;
static tpcn::storage g_mem2;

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

int main(int argc, char **argv) {
    if (argc != 4) {
        std::fprintf(stderr, "usage: %s MODEL.tpcn SCENES.txt OUT.txt\n", argv[0]);
        return 2;
    }
    std::size_t len = 0;
    unsigned char *model = read_file(argv[1], &len);
    test_scenes scenes;
    if (!model || read_scenes(argv[2], &scenes) != 0) return 2;
    FILE *out = std::fopen(argv[3], "w");
    if (!out) return 2;

    test_errors(model, len);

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
    std::free(model);
    free_scenes(&scenes);
    std::printf("cpp_api: %d passed, %d failed\n", g_passed, g_failed);
    return g_failed == 0 ? 0 : 1;
}
