/*
 * C11 test of the tpcn C API, linked against the real static library (-ltpcn -lm).
 *
 * usage: test_api MODEL.tpcn SCENES.txt CAPACITY_DIR OUT_VIEWS.txt OUT_COPIES.txt OUT_INT8.txt OUT_INT8_SMALL.txt
 *
 * MODEL.tpcn is the shipped int8 model models/default.tpcn (any valid blob works). CAPACITY_DIR holds width.tpcn,
 * nsample.tpcn and head.tpcn: models that exceed one engine capacity each; f32.tpcn, a valid float model for
 * the one fault an int8 blob cannot have (a NaN weight); and scores.tpcn, a valid float model with mode scores
 * (probabilities that sum to 1, whether MODEL.tpcn has them or not).
 *
 * - engine A: static storage, model read from MODEL.tpcn, scenes given with tpcn_scene_set (even scenes) or
 *   tpcn_scene_add (odd scenes), results printed from the zero-copy views to OUT_VIEWS;
 *   then all scenes again in reverse order (OUT_VIEWS has both passes);
 * - engine B: aligned_alloc storage, the model embedded at compile time (model_blob.h), results printed from
 *   tpcn_result_copy to OUT_COPIES, in a second thread while A runs (independent engines, no shared state);
 * - the int8 kinds (TPCN_ENGINE_INT8, TPCN_ENGINE_INT8_SMALL; static storage of the header's sizes) predict every
 *   scene, printed to OUT_INT8 and OUT_INT8_SMALL (a scene a kind cannot hold: a `rejected` line with the call);
 *   their sizes, capacities, the bad kinds, a float model and a scene over the small kind's capacity are checked;
 * - every status the API can return is provoked and checked;
 * - prints "probabilities N" (tpcn_engine_has_probabilities of MODEL.tpcn) to stdout.
 * The Rust test (ffi_tests/tests/c_api.rs) compares both outputs with the Rust API's, bit for bit.
 */
#include <math.h>
#include <pthread.h>
#include <stdalign.h>

#include "common.h"
#include "model_blob.h"

static alignas(TPCN_ENGINE_ALIGN) unsigned char engine_a_mem[TPCN_ENGINE_SIZE];
static alignas(TPCN_INT8_ENGINE_ALIGN) unsigned char int8_mem[TPCN_INT8_ENGINE_SIZE];
static alignas(TPCN_INT8_SMALL_ENGINE_ALIGN) unsigned char int8_small_mem[TPCN_INT8_SMALL_ENGINE_SIZE];

/* CRC-32 (IEEE, as zlib) of the blob from byte 20, stored at byte 16: lets the test make blobs whose checksum is
 * right and whose content is not. */
static uint32_t crc32(const unsigned char *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    int k;
    for (i = 0; i < n; i++) {
        c ^= p[i];
        for (k = 0; k < 8; k++) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    }
    return ~c;
}

static void put_u32(unsigned char *p, uint32_t v) {
    p[0] = (unsigned char)v;
    p[1] = (unsigned char)(v >> 8);
    p[2] = (unsigned char)(v >> 16);
    p[3] = (unsigned char)(v >> 24);
}

static uint32_t get_u32(const unsigned char *p) {
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static void fix_crc(unsigned char *blob, size_t len) {
    put_u32(blob + 16, crc32(blob + 20, len - 20));
}

static tpcn_status init_status(void *mem, size_t mem_len, const void *model, size_t len) {
    tpcn_engine *e = (tpcn_engine *)&e; /* anything but NULL: a failed init must write NULL */
    tpcn_status s = tpcn_engine_init(mem, mem_len, model, len, &e);
    if (s != TPCN_STATUS_OK && e != NULL) {
        fprintf(stderr, "failed init left a handle\n");
        g_failed++;
    }
    return s;
}

static void test_versions(void) {
    CHECK(tpcn_abi_version() == TPCN_ABI_VERSION);
    CHECK(tpcn_blob_format_version() == TPCN_BLOB_FORMAT_VERSION);
    CHECK(tpcn_engine_size() == TPCN_ENGINE_SIZE);
    CHECK(tpcn_engine_align() == TPCN_ENGINE_ALIGN);
    CHECK(tpcn_version() != NULL && strlen(tpcn_version()) >= 5);
    CHECK(strcmp(tpcn_status_str(TPCN_STATUS_OK), "ok") == 0);
    CHECK(strcmp(tpcn_status_str(-7), "unknown status") == 0);
    CHECK(strcmp(tpcn_status_str(TPCN_STATUS_SCENE_NO_TARGET), "scene has no target") == 0);
}

static void test_init_errors(const unsigned char *model, size_t len, const char *capacity_dir) {
    unsigned char *bad = (unsigned char *)malloc(len);
    unsigned char *mem = engine_a_mem;
    tpcn_error_info info;
    CHECK(bad != NULL);
    if (!bad) return;

    CHECK_STATUS(tpcn_engine_init(mem, TPCN_ENGINE_SIZE, model, len, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(init_status(NULL, TPCN_ENGINE_SIZE, model, len), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, NULL, len), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(init_status(mem + 8, TPCN_ENGINE_SIZE - 8, model, len), TPCN_STATUS_MISALIGNED);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE - 1, model, len), TPCN_STATUS_MEMORY_TOO_SMALL);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, mem + 1000, len), TPCN_STATUS_OVERLAP);

    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, model, 100), TPCN_STATUS_MODEL_TOO_SHORT);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, model, len - 1), TPCN_STATUS_MODEL_LENGTH);
    memcpy(bad, model, len);
    bad[0] ^= 0xFF;
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_BAD_MAGIC);
    memcpy(bad, model, len);
    put_u32(bad + 8, 99);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_VERSION);
    /* a corrupted weight: one bit flipped near the end */
    memcpy(bad, model, len);
    bad[len - 77] ^= 0x04;
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_CHECKSUM);
    CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_CHECKSUM);
    CHECK(info.status == TPCN_STATUS_MODEL_CHECKSUM && info.limit >= 0 && info.value >= 0 && info.limit != info.value);
    CHECK(strstr(info.message, "checksum") != NULL);
    /* well-formed checksums over wrong content */
    memcpy(bad, model, len);
    put_u32(bad + 40, 0); /* config width 0 */
    fix_crc(bad, len);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_CONFIG);
    CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_CONFIG);
    CHECK(strstr(info.message, "width") != NULL);
    memcpy(bad, model, len);
    put_u32(bad + 24, 100000); /* tensor count */
    fix_crc(bad, len);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_TABLE);
    memcpy(bad, model, len);
    bad[160 + 2] = 7; /* dtype code of the first tensor */
    fix_crc(bad, len);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_TENSOR_DTYPE);
    CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_TENSOR_DTYPE);
    CHECK(info.value == 7 && info.tensor == (int64_t)(bad[160] | (bad[161] << 8)));
    memcpy(bad, model, len);
    bad[160 + 4] ^= 1; /* first dimension of the first tensor */
    fix_crc(bad, len);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_TENSOR_SHAPE);
    {
        /* one fault per tensor-table field (entry: id u16, dtype u8, rank u8, dims 3 x u32, offset, length,
         * 2 reserved u32), each with a correct checksum */
        unsigned char *e0 = bad + 160, *e1 = bad + 160 + 32;
        uint32_t off0 = (uint32_t)e0[16] | (uint32_t)e0[17] << 8 | (uint32_t)e0[18] << 16 | (uint32_t)e0[19] << 24;
        uint32_t len0 = (uint32_t)e0[20] | (uint32_t)e0[21] << 8 | (uint32_t)e0[22] << 16 | (uint32_t)e0[23] << 24;
        uint32_t count = (uint32_t)bad[24] | (uint32_t)bad[25] << 8;
        const unsigned char nan_bits[4] = {0x00, 0x00, 0xC0, 0x7F};
        int fault;
        for (fault = 0; fault < 8; fault++) {
            static const tpcn_status want[8] = {
                TPCN_STATUS_MODEL_TENSOR_UNKNOWN,    TPCN_STATUS_MODEL_TENSOR_DUPLICATE,
                TPCN_STATUS_MODEL_TENSOR_MISSING,    TPCN_STATUS_MODEL_TENSOR_MISALIGNED,
                TPCN_STATUS_MODEL_TENSOR_OUT_OF_BOUNDS, TPCN_STATUS_MODEL_TENSOR_LENGTH,
                TPCN_STATUS_MODEL_TENSOR_RESERVED,   TPCN_STATUS_MODEL_TENSOR_NON_FINITE,
            };
            memcpy(bad, model, len);
            switch (fault) {
            case 0: e0[0] = 250; e0[1] = 0; break;                 /* id 250: no such tensor */
            case 1: e1[0] = e0[0]; e1[1] = e0[1]; break;           /* entry 1 repeats entry 0's id */
            case 2: put_u32(bad + 24, count - 1); break;           /* the last entry dropped */
            case 3: put_u32(e0 + 16, off0 + 4); break;             /* offset not 64-aligned */
            case 4: put_u32(e0 + 16, (uint32_t)len); break;        /* data past the end */
            case 5: put_u32(e0 + 20, len0 - 4); break;             /* one element short */
            case 6: put_u32(e0 + 28, 1); break;                    /* record length 1 (float: a reserved word) */
            default:
                if (e0[2] == 2) {
                    /* int8: no weight value is invalid; a NaN scale in the quantization record is QUANT */
                    uint32_t q0 = (uint32_t)e0[24] | (uint32_t)e0[25] << 8 | (uint32_t)e0[26] << 16 |
                                  (uint32_t)e0[27] << 24;
                    memcpy(bad + q0, nan_bits, 4);
                } else {
                    memcpy(bad + off0, nan_bits, 4); /* a NaN weight */
                }
                break;
            }
            fix_crc(bad, len);
            {
                tpcn_status w = (fault == 7 && e0[2] == 2) ? TPCN_STATUS_MODEL_TENSOR_QUANT : want[fault];
                CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), w);
                CHECK_STATUS(tpcn_model_check(bad, len, &info), w);
            }
            CHECK(info.tensor >= 0 && strstr(info.message, "blob tensor") != NULL);
        }
    }
    /* activation bits (header 156..160) neither 8 nor 12, checksum right */
    memcpy(bad, model, len);
    bad[156] = 9;
    fix_crc(bad, len);
    CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_CONFIG);
    CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_CONFIG);
    CHECK(strstr(info.message, "act_bits") != NULL);
    /* a padding byte set (the last byte before the data section, past the table), checksum right */
    {
        size_t table_end = 160 + 32 * (size_t)get_u32(model + 24), data = get_u32(model + 28);
        CHECK(table_end < data && data <= len);
        if (table_end < data && data <= len) {
            memcpy(bad, model, len);
            bad[data - 1] = 0x5A;
            fix_crc(bad, len);
            CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_PADDING);
            CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_PADDING);
            CHECK(info.value == (int64_t)(data - 1) && strstr(info.message, "padding") != NULL);
        }
    }
    /* a NaN weight of a float model */
    {
        char path[4096];
        size_t n = 0;
        unsigned char *f;
        snprintf(path, sizeof path, "%s/f32.tpcn", capacity_dir);
        f = read_file(path, &n);
        CHECK(f != NULL && n > 160 + 32 && f[160 + 2] == 0);
        if (f) {
            const unsigned char nan_bits[4] = {0x00, 0x00, 0xC0, 0x7F};
            uint32_t off = (uint32_t)f[176] | (uint32_t)f[177] << 8 | (uint32_t)f[178] << 16 | (uint32_t)f[179] << 24;
            CHECK_STATUS(tpcn_model_check(f, n, &info), TPCN_STATUS_OK);
            memcpy(f + off, nan_bits, 4);
            fix_crc(f, n);
            CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, f, n), TPCN_STATUS_MODEL_TENSOR_NON_FINITE);
            CHECK_STATUS(tpcn_model_check(f, n, &info), TPCN_STATUS_MODEL_TENSOR_NON_FINITE);
            CHECK(info.tensor == (int64_t)(f[160] | (f[161] << 8)));
            free(f);
        }
    }
    /* models that do not fit the engine's capacities */
    {
        static const char *names[3] = {"width.tpcn", "nsample.tpcn", "head.tpcn"};
        static const tpcn_status want[3] = {TPCN_STATUS_CAPACITY_WIDTH, TPCN_STATUS_CAPACITY_NSAMPLE,
                                            TPCN_STATUS_CAPACITY_HEAD_WIDTH};
        static const int64_t limit[3] = {64, 32, 512}, value[3] = {80, 40, 600};
        int k;
        for (k = 0; k < 3; k++) {
            char path[4096];
            size_t n = 0;
            unsigned char *blob;
            snprintf(path, sizeof path, "%s/%s", capacity_dir, names[k]);
            blob = read_file(path, &n);
            CHECK(blob != NULL);
            if (!blob) continue;
            CHECK_STATUS(init_status(mem, TPCN_ENGINE_SIZE, blob, n), want[k]);
            CHECK_STATUS(tpcn_model_check(blob, n, &info), want[k]);
            CHECK(info.limit == limit[k] && info.value == value[k]);
            free(blob);
        }
    }
    CHECK_STATUS(tpcn_model_check(model, len, NULL), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_model_check(model, len, &info), TPCN_STATUS_OK);
    CHECK(info.status == TPCN_STATUS_OK);
    free(bad);
}

static void test_scene_errors(tpcn_engine *e) {
    double x[8] = {0, 1, 2, 3, 4, 5, 6, 7}, y[8] = {0};
    int32_t f[8] = {12, 13, 14, 15, 16, 17, 18, 19};
    int32_t bad_order[3] = {3, 5, 4}, dup[2] = {3, 3}, out_of_range[2] = {0, 20}, lane1[2] = {0, 1};
    double nan_x[2] = {0.0, NAN};
    tpcn_error_info info;
    size_t n = 99, i;
    tpcn_agent_view v;
    tpcn_scene_arrays a;
    uint8_t kinds[2] = {TPCN_KIND_TARGET, 9};
    int64_t tracks[2] = {1, 2};
    uint32_t lengths[2] = {8, 1};
    double *lane_x;
    int32_t *lane_f;

    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_SCENE_NO_TARGET);
    CHECK_STATUS(tpcn_result_count(e, &n), TPCN_STATUS_NO_RESULT);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, y, f, 0, NULL), TPCN_STATUS_SCENE_EMPTY_INSTANCE);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, nan_x, y, f, 2, NULL), TPCN_STATUS_SCENE_NON_FINITE);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.status == TPCN_STATUS_SCENE_NON_FINITE && info.instance == 0 && info.point == 1);
    CHECK(strcmp(info.message, "scene: instance 0 point 1: coordinate not finite") == 0);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, y, out_of_range, 2, NULL),
                 TPCN_STATUS_SCENE_FRAME_OUT_OF_RANGE);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.point == 1 && info.frame == 20);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 1, x, y, lane1, 2, NULL), TPCN_STATUS_SCENE_FRAME_OUT_OF_RANGE);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, y, bad_order, 3, NULL),
                 TPCN_STATUS_SCENE_FRAME_OUT_OF_ORDER);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, y, dup, 2, NULL), TPCN_STATUS_SCENE_FRAME_DUPLICATED);
    CHECK_STATUS(tpcn_scene_add(e, 3, 1, x, y, f, 8, NULL), TPCN_STATUS_INVALID_KIND);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, NULL, y, f, 8, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 1, (const double *)((const char *)x + 1), y, f, 4, NULL),
                 TPCN_STATUS_MISALIGNED);
    CHECK_STATUS(tpcn_scene_count(e, &n, NULL), TPCN_STATUS_OK);
    CHECK(n == 0); /* every failed add left the scene unchanged */

    /* target not observed now, then a second target */
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_TARGET, 7, x, y, f, 7, NULL), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_SCENE_TARGET_NOT_OBSERVED_NOW);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_TARGET, 8, x, y, f, 8, NULL), TPCN_STATUS_SCENE_TWO_TARGETS);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.instance == 1 && info.value == 0);

    /* capacities of the scene: 1024 instances, 8192 points */
    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
    for (i = 0; i < TPCN_SCENE_MAX_INSTANCES; i++) {
        double lx = (double)i;
        int32_t lf = 0;
        tpcn_status s = tpcn_scene_add(e, TPCN_KIND_LANE, (int64_t)i, &lx, y, &lf, 1, NULL);
        if (s != TPCN_STATUS_OK) {
            CHECK_STATUS(s, TPCN_STATUS_OK);
            break;
        }
    }
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 1, x, y, lane1, 1, NULL), TPCN_STATUS_SCENE_TOO_MANY_INSTANCES);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.instance == TPCN_SCENE_MAX_INSTANCES && info.limit == TPCN_SCENE_MAX_INSTANCES);
    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
    lane_x = (double *)calloc(TPCN_SCENE_MAX_POINTS + 1, sizeof(double));
    lane_f = (int32_t *)calloc(TPCN_SCENE_MAX_POINTS + 1, sizeof(int32_t));
    CHECK(lane_x && lane_f);
    if (lane_x && lane_f) {
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 1, lane_x, lane_x, lane_f, TPCN_SCENE_MAX_POINTS + 1, NULL),
                     TPCN_STATUS_SCENE_TOO_MANY_POINTS);
        CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
        CHECK(info.point == TPCN_SCENE_MAX_POINTS && info.limit == TPCN_SCENE_MAX_POINTS);
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 1, lane_x, lane_x, lane_f, TPCN_SCENE_MAX_POINTS, NULL),
                     TPCN_STATUS_OK);
    }
    free(lane_x);
    free(lane_f);

    /* flat arrays: an unknown kind, lengths that do not add up, NULL */
    a.n_instances = 2;
    a.kinds = kinds;
    a.tracks = tracks;
    a.lengths = lengths;
    a.n_points = 8;
    a.x = x;
    a.y = y;
    a.frames = f;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_LENGTH_MISMATCH); /* lengths 8 + 1, n_points 8 */
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.limit == 8 && info.value == 9);
    lengths[1] = 0;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_INVALID_KIND);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.instance == 1 && info.value == 9);
    kinds[1] = TPCN_KIND_AGENT;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_SCENE_EMPTY_INSTANCE);
    CHECK_STATUS(tpcn_scene_count(e, &n, NULL), TPCN_STATUS_OK);
    CHECK(n == 0); /* a failed set leaves the scene empty */
    a.n_instances = 1;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_set(e, NULL), TPCN_STATUS_NULL_POINTER);
    a.x = NULL;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_NULL_POINTER);

    /* a single-target scene predicts; then index out of range */
    a.x = x;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_result_count(e, &n), TPCN_STATUS_OK);
    CHECK(n == 1);
    CHECK_STATUS(tpcn_result_agent(e, 1, &v), TPCN_STATUS_INDEX_OUT_OF_RANGE);
    CHECK_STATUS(tpcn_result_agent(e, 0, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_agent(e, 0, &v), TPCN_STATUS_OK);
    CHECK(v.track == 1 && v.modes >= 1 && v.modes <= TPCN_MAX_MODES && v.horizon == TPCN_HORIZON);
    CHECK(isfinite(v.world[0]) && isfinite(v.world[v.modes * v.horizon * 2 - 1]));

    /* more forecast agents than the engine holds: 300 agents around the target */
    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_TARGET, 7, x, y, f, 8, NULL), TPCN_STATUS_OK);
    for (i = 0; i < 300; i++) {
        double ax[2] = {7.0 + (double)(i % 20), 7.0 + (double)(i % 20) + 0.5};
        double ay[2] = {1.0 + (double)(i / 20), 1.0 + (double)(i / 20)};
        int32_t af[2] = {18, 19};
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 100 + (int64_t)i, ax, ay, af, 2, NULL), TPCN_STATUS_OK);
    }
    CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_CAPACITY_AGENTS);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.limit == TPCN_MAX_AGENTS && info.value == 301);
    CHECK_STATUS(tpcn_result_agent(e, 0, &v), TPCN_STATUS_NO_RESULT);
}

/* Issue #20: the input contract. Coordinates beyond TPCN_MAX_COORDINATE, a step beyond TPCN_MAX_STEP per frame and
 * a second agent with a used track id each have their status, naming the instance and point (the message too); agents
 * cropped away are counted in tpcn_counters.agents_not_forecast. */
static void test_input_contract(tpcn_engine *e) {
    double x[3] = {0, 1, 2}, y[3] = {0, 0, 0}, far_x[3] = {0, 1, 1e300}, fast_x[2] = {0, 1e6};
    int32_t f[3] = {17, 18, 19}, lane_f[3] = {0, 0, 0};
    uint8_t kinds[2] = {TPCN_KIND_TARGET, TPCN_KIND_LANE};
    int64_t tracks[2] = {1, 2};
    uint32_t lengths[2] = {3, 3};
    double set_x[6] = {0, 1, 2, 0, 5, -2e7}, set_y[6] = {0};
    int32_t set_f[6] = {17, 18, 19, 0, 0, 0};
    tpcn_scene_arrays a;
    tpcn_error_info info;
    tpcn_counters c;
    size_t n = 99, i;

    CHECK(TPCN_MAX_COORDINATE == 1e7 && TPCN_MAX_STEP == 100.0);
    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 3, far_x, y, f, 3, NULL), TPCN_STATUS_SCENE_COORDINATE_OUT_OF_RANGE);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.status == TPCN_STATUS_SCENE_COORDINATE_OUT_OF_RANGE && info.instance == 0 && info.point == 2);
    CHECK(strcmp(info.message, "scene: instance 0 point 2: coordinate beyond 1e7 m") == 0);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_TARGET, 3, fast_x, y, f + 1, 2, NULL), TPCN_STATUS_SCENE_TOO_FAST);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.status == TPCN_STATUS_SCENE_TOO_FAST && info.instance == 0 && info.point == 1);
    CHECK(strcmp(info.message, "scene: instance 0 point 1: more than 100 m per frame from the previous point") == 0);
    CHECK_STATUS(tpcn_scene_count(e, &n, NULL), TPCN_STATUS_OK);
    CHECK(n == 0);

    /* the same agent track twice (the target counts); a lane may reuse it */
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_TARGET, 5, x, y, f, 3, NULL), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 5, x, y, lane_f, 3, NULL), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 5, x, y, f, 3, NULL), TPCN_STATUS_SCENE_DUPLICATE_TRACK);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.status == TPCN_STATUS_SCENE_DUPLICATE_TRACK && info.instance == 2 && info.value == 0);
    CHECK(strcmp(info.message, "scene: instances 0 and 2 are agents with the same track id 5") == 0);

    /* the flat arrays: instance 1 point 2 (x = -2e7) is out of range */
    a.n_instances = 2;
    a.kinds = kinds;
    a.tracks = tracks;
    a.lengths = lengths;
    a.n_points = 6;
    a.x = set_x;
    a.y = set_y;
    a.frames = set_f;
    CHECK_STATUS(tpcn_scene_set(e, &a), TPCN_STATUS_SCENE_COORDINATE_OUT_OF_RANGE);
    CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
    CHECK(info.instance == 1 && info.point == 2);
    CHECK(strcmp(info.message, "scene: instance 1 point 2: coordinate beyond 1e7 m") == 0);

    /* 300 agents outside the crop (100 m ahead) and one inside: 2 forecast, 300 counted as not forecast */
    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_TARGET, 7, x, y, f, 3, NULL), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 8, x, y, f, 2, NULL), TPCN_STATUS_OK);
    for (i = 0; i < 300; i++) {
        double ax[1] = {100.0 + (double)i}, ay[1] = {0.0};
        int32_t af[1] = {19};
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_AGENT, 100 + (int64_t)i, ax, ay, af, 1, NULL), TPCN_STATUS_OK);
    }
    CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_result_counters(e, &c), TPCN_STATUS_OK);
    CHECK(c.agents == 2 && c.agents_not_forecast == 300 && c.points_cropped == 300);
    if (c.agents != 2 || c.agents_not_forecast != 300)
        fprintf(stderr, "  (agents %llu, not forecast %llu)\n", (unsigned long long)c.agents,
                (unsigned long long)c.agents_not_forecast);
}

static void test_handles(const unsigned char *model, size_t len) {
    unsigned char *mem = (unsigned char *)aligned_alloc(TPCN_ENGINE_ALIGN, TPCN_ENGINE_SIZE);
    tpcn_engine *e = NULL;
    tpcn_counters c;
    size_t n;
    uint32_t has = 0;
    CHECK(mem != NULL);
    if (!mem) return;
    memset(mem, 0, TPCN_ENGINE_SIZE);
    /* never initialised */
    CHECK_STATUS(tpcn_predict((tpcn_engine *)mem), TPCN_STATUS_NOT_INITIALIZED);
    CHECK_STATUS(tpcn_scene_clear(NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_count((tpcn_engine *)(mem + 4), &n), TPCN_STATUS_MISALIGNED);
    CHECK_STATUS(tpcn_engine_has_probabilities((tpcn_engine *)mem, &has), TPCN_STATUS_NOT_INITIALIZED);
    CHECK_STATUS(tpcn_engine_has_probabilities(NULL, &has), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_engine_init(mem, TPCN_ENGINE_SIZE, model, len, &e), TPCN_STATUS_OK);
    CHECK((void *)e == (void *)mem);
    CHECK_STATUS(tpcn_result_counters(e, &c), TPCN_STATUS_NO_RESULT);
    CHECK_STATUS(tpcn_engine_last_error(e, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_engine_deinit(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_engine_deinit(e), TPCN_STATUS_NOT_INITIALIZED);
    CHECK_STATUS(tpcn_scene_count(e, &n, &n), TPCN_STATUS_NOT_INITIALIZED);
    CHECK_STATUS(tpcn_engine_has_probabilities(e, &has), TPCN_STATUS_NOT_INITIALIZED);
    free(mem);
}

/* The probabilities of one agent: K values in (0, 1] summing to 1 if the model has mode scores, else all 0. */
/* Issue #20: tpcn_scene_set empties the scene on every rejected argument (NULL or misaligned struct, a NULL or
 * misaligned array, a length too large to address, lengths that do not sum, an unknown kind), so the next
 * tpcn_predict sees an empty scene and never runs on the previous one. */
static void test_scene_set_error_empties_scene(tpcn_engine *e) {
    double x[8] = {0, 1, 2, 3, 4, 5, 6, 7}, y[8] = {0};
    int32_t f[8] = {12, 13, 14, 15, 16, 17, 18, 19};
    uint8_t kinds[1] = {TPCN_KIND_TARGET}, bad_kind[1] = {9};
    int64_t tracks[1] = {1};
    uint32_t lengths[1] = {8}, bad_lengths[1] = {7};
    alignas(16) unsigned char raw[sizeof(tpcn_scene_arrays) + 16];
    tpcn_scene_arrays good, a;
    size_t n;
    int k;
    good.n_instances = 1;
    good.kinds = kinds;
    good.tracks = tracks;
    good.lengths = lengths;
    good.n_points = 8;
    good.x = x;
    good.y = y;
    good.frames = f;
    for (k = 0; k < 8; k++) {
        const tpcn_scene_arrays *arg = &a;
        a = good;
        switch (k) {
        case 0: arg = NULL; break;
        case 1: /* the struct itself misaligned */
            memcpy(raw + 1, &good, sizeof good);
            arg = (const tpcn_scene_arrays *)(const void *)(raw + 1);
            break;
        case 2: a.x = (const double *)(const void *)((const char *)x + 1); break;
        case 3: a.frames = NULL; break;
        case 4: a.lengths = bad_lengths; break;
        case 5: a.kinds = bad_kind; break;
        case 6: a.n_points = SIZE_MAX; break;
        default: a.tracks = NULL; break;
        }
        CHECK_STATUS(tpcn_scene_set(e, &good), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_OK);
        CHECK(tpcn_scene_set(e, arg) != TPCN_STATUS_OK);
        n = 99;
        CHECK_STATUS(tpcn_scene_count(e, &n, NULL), TPCN_STATUS_OK);
        CHECK(n == 0);
        CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_SCENE_NO_TARGET);
        if (n != 0) fprintf(stderr, "  (scene_set fault %d left %zu instances)\n", k, n);
    }
}

/* Issue #20: tpcn_engine_deinit(NULL) is a no-op that returns OK (as the header says NULL may be passed). */
static void test_deinit_null(void) {
    CHECK_STATUS(tpcn_engine_deinit(NULL), TPCN_STATUS_OK);
}

/* Issue #20: the out pointer is checked before the result: with no prediction yet, NULL is NULL_POINTER (and a
 * misaligned out pointer MISALIGNED), not NO_RESULT. */
static void test_result_null_out_first(const unsigned char *model, size_t len) {
    unsigned char *mem = (unsigned char *)aligned_alloc(TPCN_ENGINE_ALIGN, TPCN_ENGINE_SIZE);
    tpcn_engine *e = NULL;
    size_t counts[2];
    tpcn_counters c;
    tpcn_agent_view v;
    tpcn_forecast *fc = (tpcn_forecast *)malloc(sizeof(tpcn_forecast));
    CHECK(mem != NULL && fc != NULL);
    if (!mem || !fc) return;
    CHECK_STATUS(tpcn_engine_init(mem, TPCN_ENGINE_SIZE, model, len, &e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_result_count(e, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_counters(e, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_agent(e, 0, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_copy(e, 0, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_agent(e, 5, NULL), TPCN_STATUS_NULL_POINTER);
    CHECK_STATUS(tpcn_result_count(e, (size_t *)(void *)((char *)counts + 1)), TPCN_STATUS_MISALIGNED);
    /* valid out pointers: then there is no result */
    CHECK_STATUS(tpcn_result_count(e, &counts[0]), TPCN_STATUS_NO_RESULT);
    CHECK_STATUS(tpcn_result_counters(e, &c), TPCN_STATUS_NO_RESULT);
    CHECK_STATUS(tpcn_result_agent(e, 0, &v), TPCN_STATUS_NO_RESULT);
    CHECK_STATUS(tpcn_result_copy(e, 0, fc), TPCN_STATUS_NO_RESULT);
    CHECK_STATUS(tpcn_engine_deinit(e), TPCN_STATUS_OK);
    free(fc);
    free(mem);
}

/* Issue #20: a misaligned array's message names the argument, not the engine memory. */
static void test_misaligned_message_names_argument(tpcn_engine *e) {
    double x[5] = {0, 1, 2, 3, 4}, y[5] = {0};
    int32_t f[5] = {15, 16, 17, 18, 19};
    size_t index[2];
    const double *xo = (const double *)(const void *)((const char *)x + 1);
    const int32_t *fo = (const int32_t *)(const void *)((const char *)f + 1);
    uint8_t kinds[1] = {TPCN_KIND_TARGET};
    int64_t tracks[1] = {1};
    uint32_t lengths[1] = {4};
    tpcn_scene_arrays a;
    tpcn_error_info info;
    static const char *names[5] = {"argument x ", "argument y ", "argument frame ", "argument index ",
                                   "argument scene->frames "};
    int k;
    a.n_instances = 1;
    a.kinds = kinds;
    a.tracks = tracks;
    a.lengths = lengths;
    a.n_points = 4;
    a.x = x;
    a.y = y;
    a.frames = fo;
    for (k = 0; k < 5; k++) {
        tpcn_status s;
        switch (k) {
        case 0: s = tpcn_scene_add(e, TPCN_KIND_AGENT, 1, xo, y, f, 4, NULL); break;
        case 1: s = tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, xo, f, 4, NULL); break;
        case 2: s = tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, y, fo, 4, NULL); break;
        case 3:
            s = tpcn_scene_add(e, TPCN_KIND_AGENT, 1, x, y, f, 4, (size_t *)(void *)((char *)index + 1));
            break;
        default: s = tpcn_scene_set(e, &a); break;
        }
        CHECK_STATUS(s, TPCN_STATUS_MISALIGNED);
        CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
        CHECK(info.status == TPCN_STATUS_MISALIGNED);
        CHECK(strstr(info.message, names[k]) == info.message && strstr(info.message, "not aligned") != NULL);
        CHECK(strstr(info.message, "engine memory") == NULL);
        if (strstr(info.message, names[k]) != info.message) fprintf(stderr, "  (message: %s)\n", info.message);
    }
}

/* Issue #20: the hints for version 1, 2 and 3 blobs fit tpcn_error_info.message whole: never cut mid-word. */
static void test_version_messages(const unsigned char *model, size_t len) {
    unsigned char *bad = (unsigned char *)malloc(len);
    static const char *tail = "reconvert the model from its safetensors with this build's tpcn-tools convert";
    tpcn_error_info info;
    uint32_t v;
    CHECK(bad != NULL);
    if (!bad) return;
    for (v = 1; v <= 3; v++) {
        size_t n;
        memcpy(bad, model, len);
        put_u32(bad + 8, v);
        fix_crc(bad, len);
        CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_VERSION);
        CHECK(info.value == (int64_t)v && info.limit == TPCN_BLOB_FORMAT_VERSION);
        n = strlen(info.message);
        CHECK(n + 1 < sizeof info.message); /* not filled to the brim: nothing was cut */
        CHECK(n >= strlen(tail) && strcmp(info.message + n - strlen(tail), tail) == 0);
        if (n < strlen(tail) || strcmp(info.message + n - strlen(tail), tail) != 0)
            fprintf(stderr, "  (version %u message: %s)\n", (unsigned)v, info.message);
    }
    free(bad);
}

/* Issue #20: an int8 weight's quantization record with values out of range (checksum right) has its own message,
 * not "reserved fields not zero". */
static void test_quant_record_fault(const unsigned char *model, size_t len) {
    unsigned char *bad = (unsigned char *)malloc(len);
    const unsigned char *e0 = model + 160;
    uint32_t q0 = (uint32_t)e0[24] | (uint32_t)e0[25] << 8 | (uint32_t)e0[26] << 16 | (uint32_t)e0[27] << 24;
    const unsigned char nan_bits[4] = {0x00, 0x00, 0xC0, 0x7F};
    const unsigned char zero_bits[4] = {0x00, 0x00, 0x00, 0x00};
    const unsigned char minus_one_bits[4] = {0x00, 0x00, 0x80, 0xBF};
    tpcn_error_info info;
    int k;
    CHECK(bad != NULL && e0[2] == 2 && q0 > 0 && q0 + 36 <= len); /* MODEL.tpcn is int8: entry 0 an int8 weight */
    if (!bad || e0[2] != 2) {
        free(bad);
        return;
    }
    for (k = 0; k < 3; k++) {
        memcpy(bad, model, len);
        switch (k) {
        case 0: memcpy(bad + q0, nan_bits, 4); break;             /* input scale NaN */
        case 1: memcpy(bad + q0 + 16, zero_bits, 4); break;       /* channel 0 weight scale 0 */
        default: memcpy(bad + q0 + 16, minus_one_bits, 4); break; /* channel 0 weight scale -1 */
        }
        fix_crc(bad, len);
        CHECK_STATUS(tpcn_model_check(bad, len, &info), TPCN_STATUS_MODEL_TENSOR_QUANT);
        CHECK_STATUS(init_status(engine_a_mem, TPCN_ENGINE_SIZE, bad, len), TPCN_STATUS_MODEL_TENSOR_QUANT);
        CHECK(info.tensor == (int64_t)(e0[0] | (e0[1] << 8)));
        CHECK(strstr(info.message, "quantization record") != NULL && strstr(info.message, "reserved") == NULL);
        CHECK(strstr(tpcn_status_str(info.status), "quantization record") != NULL);
        if (strstr(info.message, "quantization record") == NULL) fprintf(stderr, "  (message: %s)\n", info.message);
    }
    free(bad);
}

/* The engine kinds: sizes (the header's constants, the library's answers and the static arrays sized by the
 * constants agree), capacities, and unknown kinds rejected everywhere a kind is taken. */
static void test_kind_sizes(const unsigned char *model, size_t len) {
    static const tpcn_engine_kind kinds[3] = {TPCN_ENGINE_ANY, TPCN_ENGINE_INT8, TPCN_ENGINE_INT8_SMALL};
    static const size_t sizes[3] = {TPCN_ENGINE_SIZE, TPCN_INT8_ENGINE_SIZE, TPCN_INT8_SMALL_ENGINE_SIZE};
    static const size_t aligns[3] = {TPCN_ENGINE_ALIGN, TPCN_INT8_ENGINE_ALIGN, TPCN_INT8_SMALL_ENGINE_ALIGN};
    static const size_t scene_points[3] = {TPCN_SCENE_MAX_POINTS, TPCN_INT8_SCENE_MAX_POINTS,
                                           TPCN_INT8_SMALL_SCENE_MAX_POINTS};
    static const size_t scene_instances[3] = {TPCN_SCENE_MAX_INSTANCES, TPCN_INT8_SCENE_MAX_INSTANCES,
                                              TPCN_INT8_SMALL_SCENE_MAX_INSTANCES};
    static const size_t agents[3] = {TPCN_MAX_AGENTS, TPCN_INT8_MAX_AGENTS, TPCN_INT8_SMALL_MAX_AGENTS};
    static const tpcn_engine_kind bad[3] = {3, 100, 0xFFFFFFFFu};
    tpcn_engine_info ki;
    tpcn_error_info info;
    tpcn_engine *e = (tpcn_engine *)&e;
    int k;
    CHECK(sizeof engine_a_mem == tpcn_engine_size_of(TPCN_ENGINE_ANY));
    CHECK(sizeof int8_mem == tpcn_engine_size_of(TPCN_ENGINE_INT8));
    CHECK(sizeof int8_small_mem == tpcn_engine_size_of(TPCN_ENGINE_INT8_SMALL));
    CHECK(TPCN_INT8_SMALL_ENGINE_SIZE < 400000 && TPCN_INT8_ENGINE_SIZE < TPCN_ENGINE_SIZE / 4);
    for (k = 0; k < 3; k++) {
        CHECK(tpcn_engine_size_of(kinds[k]) == sizes[k]);
        CHECK(tpcn_engine_align_of(kinds[k]) == aligns[k]);
        CHECK_STATUS(tpcn_engine_kind_info(kinds[k], &ki), TPCN_STATUS_OK);
        CHECK(ki.kind == kinds[k] && ki.size == sizes[k] && ki.align == aligns[k]);
        CHECK(ki.scene_max_points == scene_points[k] && ki.scene_max_instances == scene_instances[k]);
        CHECK(ki.max_agents == agents[k] && ki.runs_float == (k == 0 ? 1u : 0u));
        CHECK(ki.max_act_bits == (k == 2 ? 8u : 12u));
    }
    CHECK_STATUS(tpcn_engine_kind_info(TPCN_ENGINE_INT8_SMALL, NULL), TPCN_STATUS_NULL_POINTER);
    for (k = 0; k < 3; k++) {
        CHECK(tpcn_engine_size_of(bad[k]) == 0 && tpcn_engine_align_of(bad[k]) == 0);
        CHECK_STATUS(tpcn_engine_kind_info(bad[k], &ki), TPCN_STATUS_INVALID_ENGINE_KIND);
        e = (tpcn_engine *)&e;
        CHECK_STATUS(tpcn_engine_init_kind(bad[k], int8_small_mem, sizeof int8_small_mem, model, len, &e),
                     TPCN_STATUS_INVALID_ENGINE_KIND);
        CHECK(e == NULL);
        CHECK_STATUS(tpcn_model_check_kind(bad[k], model, len, &info), TPCN_STATUS_INVALID_ENGINE_KIND);
        CHECK(info.value == (int64_t)bad[k] && strstr(info.message, "TPCN_ENGINE_*") != NULL);
    }
    CHECK(strcmp(tpcn_status_str(TPCN_STATUS_INVALID_ENGINE_KIND), "engine kind is not one of TPCN_ENGINE_*") == 0);
}

/* The int8 kinds: a float model is refused (memory untouched), memory too small or misaligned for the kind, and
 * the small kind's scene capacities (2048 points, 128 instances) named in the error. */
static void test_kind_errors(const unsigned char *model, size_t len, const char *capacity_dir) {
    char path[4096];
    size_t n = 0, i;
    unsigned char *f32;
    tpcn_error_info info;
    tpcn_engine_info ki;
    tpcn_engine *e = NULL;
    double *xs;
    int32_t *fs;
    snprintf(path, sizeof path, "%s/f32.tpcn", capacity_dir);
    f32 = read_file(path, &n);
    CHECK(f32 != NULL);
    if (f32) {
        int k;
        for (k = 0; k < 2; k++) {
            tpcn_engine_kind kind = k == 0 ? TPCN_ENGINE_INT8 : TPCN_ENGINE_INT8_SMALL;
            unsigned char *mem = k == 0 ? int8_mem : int8_small_mem;
            size_t mem_len = k == 0 ? sizeof int8_mem : sizeof int8_small_mem;
            memset(mem, 0x5A, 64);
            e = (tpcn_engine *)&e;
            CHECK_STATUS(tpcn_engine_init_kind(kind, mem, mem_len, f32, n, &e), TPCN_STATUS_MODEL_PRECISION);
            CHECK(e == NULL && mem[0] == 0x5A && mem[63] == 0x5A);
            CHECK_STATUS(tpcn_model_check_kind(kind, f32, n, &info), TPCN_STATUS_MODEL_PRECISION);
            CHECK(info.value == (int64_t)kind && strstr(info.message, "int8 models only") != NULL);
            CHECK(strstr(info.message, k == 0 ? "TPCN_ENGINE_INT8 " : "TPCN_ENGINE_INT8_SMALL ") == info.message);
        }
        CHECK_STATUS(tpcn_model_check_kind(TPCN_ENGINE_ANY, f32, n, &info), TPCN_STATUS_OK);
        free(f32);
    }
    CHECK_STATUS(tpcn_engine_init_kind(TPCN_ENGINE_INT8, int8_small_mem, sizeof int8_small_mem, model, len, &e),
                 TPCN_STATUS_MEMORY_TOO_SMALL);
    CHECK_STATUS(tpcn_engine_init_kind(TPCN_ENGINE_INT8_SMALL, int8_small_mem, TPCN_INT8_SMALL_ENGINE_SIZE - 1, model,
                                       len, &e),
                 TPCN_STATUS_MEMORY_TOO_SMALL);
    CHECK_STATUS(tpcn_engine_init_kind(TPCN_ENGINE_INT8_SMALL, int8_mem + 8, TPCN_INT8_SMALL_ENGINE_SIZE, model, len,
                                       &e),
                 TPCN_STATUS_MISALIGNED);

    if (get_u32(model + 156) != 8) {
        /* a 12-bit model: the small kind (8-bit activation words) refuses it, naming the bits */
        CHECK_STATUS(
            tpcn_engine_init_kind(TPCN_ENGINE_INT8_SMALL, int8_small_mem, sizeof int8_small_mem, model, len, &e),
            TPCN_STATUS_MODEL_ACTIVATION_BITS);
        CHECK_STATUS(tpcn_model_check_kind(TPCN_ENGINE_INT8_SMALL, model, len, &info),
                     TPCN_STATUS_MODEL_ACTIVATION_BITS);
        CHECK(info.limit == 8 && info.value == (int64_t)get_u32(model + 156));
        return;
    }
    CHECK_STATUS(tpcn_engine_init_kind(TPCN_ENGINE_INT8_SMALL, int8_small_mem, sizeof int8_small_mem, model, len, &e),
                 TPCN_STATUS_OK);
    if (e == NULL) return;
    CHECK_STATUS(tpcn_engine_get_info(e, &ki), TPCN_STATUS_OK);
    CHECK(ki.kind == TPCN_ENGINE_INT8_SMALL && ki.size == TPCN_INT8_SMALL_ENGINE_SIZE && ki.max_points == 1024);
    CHECK_STATUS(tpcn_engine_get_info(e, NULL), TPCN_STATUS_NULL_POINTER);
    xs = (double *)calloc(TPCN_INT8_SMALL_SCENE_MAX_POINTS + 1, sizeof(double));
    fs = (int32_t *)calloc(TPCN_INT8_SMALL_SCENE_MAX_POINTS + 1, sizeof(int32_t));
    CHECK(xs && fs);
    if (xs && fs) {
        for (i = 0; i <= TPCN_INT8_SMALL_SCENE_MAX_POINTS; i++) xs[i] = 0.01 * (double)i;
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 1, xs, xs, fs, TPCN_INT8_SMALL_SCENE_MAX_POINTS + 1, NULL),
                     TPCN_STATUS_SCENE_TOO_MANY_POINTS);
        CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
        CHECK(info.instance == 0 && info.point == 2048 && info.limit == 2048);
        CHECK(strstr(info.message, "more than 2048 points") != NULL);
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 1, xs, xs, fs, TPCN_INT8_SMALL_SCENE_MAX_POINTS, NULL),
                     TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_OK);
        for (i = 0; i < TPCN_INT8_SMALL_SCENE_MAX_INSTANCES; i++)
            CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, (int64_t)i, xs + i, xs, fs, 1, NULL), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_scene_add(e, TPCN_KIND_LANE, 999, xs, xs, fs, 1, NULL), TPCN_STATUS_SCENE_TOO_MANY_INSTANCES);
        CHECK_STATUS(tpcn_engine_last_error(e, &info), TPCN_STATUS_OK);
        CHECK(info.instance == 128 && info.limit == 128);
    }
    free(xs);
    free(fs);
    CHECK_STATUS(tpcn_engine_deinit(e), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_scene_clear(e), TPCN_STATUS_NOT_INITIALIZED);
}

static void print_result(FILE *out, tpcn_engine *e, int64_t id, int copies);

/* One int8 kind predicts every scene (static memory, the model read from the file) into `out`; a scene the kind
 * cannot hold is a `rejected` line naming the call (the Rust side writes the same). */
static void run_kind(tpcn_engine_kind kind, unsigned char *mem, size_t mem_len, const unsigned char *model,
                     size_t len, const test_scenes *scenes, FILE *out) {
    tpcn_engine *e = NULL;
    size_t i;
    tpcn_status s = tpcn_engine_init_kind(kind, mem, mem_len, model, len, &e);
    if (s == TPCN_STATUS_MODEL_ACTIVATION_BITS) {
        /* the small kind and a 12-bit model */
        for (i = 0; i < scenes->n; i++) fprintf(out, "scene %" PRId64 " rejected at init\n", scenes->scenes[i].id);
        return;
    }
    CHECK_STATUS(s, TPCN_STATUS_OK);
    if (!e) return;
    for (i = 0; i < scenes->n; i++) {
        const test_scene *sc = &scenes->scenes[i];
        tpcn_scene_arrays arrays = scene_arrays(sc);
        s = i % 2 == 0 ? tpcn_scene_set(e, &arrays) : add_scene(e, sc);
        if (s != TPCN_STATUS_OK) {
            fprintf(out, "scene %" PRId64 " rejected at scene_set\n", sc->id);
            continue;
        }
        s = tpcn_predict(e);
        if (s != TPCN_STATUS_OK) {
            fprintf(out, "scene %" PRId64 " rejected at predict\n", sc->id);
            continue;
        }
        print_result(out, e, sc->id, i % 2);
    }
    CHECK_STATUS(tpcn_engine_deinit(e), TPCN_STATUS_OK);
}

static void check_probabilities(const float *prob, uint32_t modes, uint32_t has) {
    uint32_t k;
    double sum = 0.0;
    int in_range = 1, zero = 1;
    CHECK(prob != NULL);
    if (!prob) return;
    for (k = 0; k < modes; k++) {
        sum += prob[k];
        in_range = in_range && prob[k] > 0.0f && prob[k] <= 1.0f;
        zero = zero && float_bits(prob[k]) == 0;
    }
    if (has)
        CHECK(in_range && fabs(sum - 1.0) < 1e-5);
    else
        CHECK(zero);
}

/* scores.tpcn (a model with mode scores): tpcn_engine_has_probabilities says so, and every agent's probabilities
 * (view and copy, the same bits) sum to 1. */
static void test_probabilities(const char *capacity_dir, const test_scene *sc) {
    char path[4096];
    size_t n = 0, len = 0, i;
    unsigned char *blob, *mem = (unsigned char *)aligned_alloc(TPCN_ENGINE_ALIGN, TPCN_ENGINE_SIZE);
    tpcn_engine *e = NULL;
    tpcn_scene_arrays arrays = scene_arrays(sc);
    uint32_t has = 7;
    static tpcn_forecast fc;
    snprintf(path, sizeof path, "%s/scores.tpcn", capacity_dir);
    blob = read_file(path, &len);
    CHECK(blob != NULL && mem != NULL);
    if (blob && mem) {
        CHECK_STATUS(tpcn_engine_init(mem, TPCN_ENGINE_SIZE, blob, len, &e), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_engine_has_probabilities(e, NULL), TPCN_STATUS_NULL_POINTER);
        CHECK_STATUS(tpcn_engine_has_probabilities(e, &has), TPCN_STATUS_OK);
        CHECK(has == 1);
        CHECK_STATUS(tpcn_scene_set(e, &arrays), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_predict(e), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_result_count(e, &n), TPCN_STATUS_OK);
        CHECK(n >= 1);
        for (i = 0; i < n; i++) {
            tpcn_agent_view v;
            CHECK_STATUS(tpcn_result_agent(e, i, &v), TPCN_STATUS_OK);
            CHECK_STATUS(tpcn_result_copy(e, i, &fc), TPCN_STATUS_OK);
            check_probabilities(v.prob, v.modes, 1);
            CHECK(v.prob != NULL && memcmp(fc.prob, v.prob, v.modes * sizeof(float)) == 0);
        }
        CHECK_STATUS(tpcn_engine_deinit(e), TPCN_STATUS_OK);
    }
    free(blob);
    free(mem);
}

/* Prints the last prediction of `e` from the views (copies = 0) or from tpcn_result_copy (copies = 1), and
 * checks that both agree. */
static void print_result(FILE *out, tpcn_engine *e, int64_t id, int copies) {
    size_t n = 0, i;
    tpcn_counters c;
    uint32_t has = 7, k;
    static tpcn_forecast fc;
    CHECK_STATUS(tpcn_engine_has_probabilities(e, &has), TPCN_STATUS_OK);
    CHECK(has == 0 || has == 1);
    CHECK_STATUS(tpcn_result_count(e, &n), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_result_counters(e, &c), TPCN_STATUS_OK);
    CHECK(c.agents == n);
    print_counters(out, id, n, &c);
    for (i = 0; i < n; i++) {
        tpcn_agent_view v;
        CHECK_STATUS(tpcn_result_agent(e, i, &v), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_result_copy(e, i, &fc), TPCN_STATUS_OK);
        CHECK(fc.track == v.track && fc.modes == v.modes && fc.instance == v.instance);
        CHECK(memcmp(fc.disp, v.disp, v.modes * sizeof(float)) == 0);
        CHECK(v.prob != NULL && memcmp(fc.prob, v.prob, v.modes * sizeof(float)) == 0);
        check_probabilities(v.prob, v.modes, has);
        for (k = fc.modes; k < TPCN_MAX_MODES; k++) CHECK(float_bits(fc.disp[k]) == 0 && float_bits(fc.prob[k]) == 0);
        CHECK(memcmp(&fc.world[0][0][0], v.world, (size_t)v.modes * TPCN_HORIZON * 2 * sizeof(double)) == 0);
        if (copies)
            print_agent(out, fc.track, fc.instance, fc.modes, fc.disp, fc.prob, &fc.world[0][0][0]);
        else
            print_agent(out, v.track, v.instance, v.modes, v.disp, v.prob, v.world);
    }
}

/* Engine B's pass, run in its own thread: counts its own checks (the CHECK counters are not shared). */
struct worker {
    tpcn_engine *e;
    const test_scenes *scenes;
    FILE *out;
    int checks, failures;
};

static void *run_worker(void *arg) {
    struct worker *w = (struct worker *)arg;
    static tpcn_forecast fc;
    size_t i, k, n;
    for (i = 0; i < w->scenes->n; i++) {
        const test_scene *sc = &w->scenes->scenes[i];
        tpcn_counters c;
        int ok = add_scene(w->e, sc) == TPCN_STATUS_OK && tpcn_predict(w->e) == TPCN_STATUS_OK &&
                 tpcn_result_count(w->e, &n) == TPCN_STATUS_OK && tpcn_result_counters(w->e, &c) == TPCN_STATUS_OK;
        w->checks++;
        if (!ok) {
            w->failures++;
            fprintf(stderr, "engine B, scene %zu: failed\n", i);
            continue;
        }
        print_counters(w->out, sc->id, n, &c);
        for (k = 0; k < n; k++) {
            w->checks++;
            if (tpcn_result_copy(w->e, k, &fc) != TPCN_STATUS_OK) {
                w->failures++;
                continue;
            }
            print_agent(w->out, fc.track, fc.instance, fc.modes, fc.disp, fc.prob, &fc.world[0][0][0]);
        }
    }
    return NULL;
}

int main(int argc, char **argv) {
    size_t len = 0, i;
    unsigned char *model;
    unsigned char *mem_b;
    tpcn_engine *a = NULL, *b = NULL;
    test_scenes scenes;
    pthread_t thread;
    struct worker worker;
    FILE *out_views, *out_copies, *out_int8, *out_small;
    if (argc != 8) {
        fprintf(stderr,
                "usage: %s MODEL.tpcn SCENES.txt CAPACITY_DIR OUT_VIEWS.txt OUT_COPIES.txt OUT_INT8.txt "
                "OUT_INT8_SMALL.txt\n",
                argv[0]);
        return 2;
    }
    model = read_file(argv[1], &len);
    if (!model || read_scenes(argv[2], &scenes) != 0) {
        fprintf(stderr, "cannot read %s or %s\n", argv[1], argv[2]);
        return 2;
    }
    out_views = fopen(argv[4], "w");
    out_copies = fopen(argv[5], "w");
    out_int8 = fopen(argv[6], "w");
    out_small = fopen(argv[7], "w");
    mem_b = (unsigned char *)aligned_alloc(TPCN_ENGINE_ALIGN, TPCN_ENGINE_SIZE);
    if (!out_views || !out_copies || !out_int8 || !out_small || !mem_b) return 2;

    test_versions();
    test_init_errors(model, len, argv[3]);
    test_handles(model, len);
    test_result_null_out_first(model, len);
    test_quant_record_fault(model, len);
    test_deinit_null();
    test_version_messages(model, len);
    test_kind_sizes(model, len);
    test_kind_errors(model, len, argv[3]);
    run_kind(TPCN_ENGINE_INT8, int8_mem, sizeof int8_mem, model, len, &scenes, out_int8);
    run_kind(TPCN_ENGINE_INT8_SMALL, int8_small_mem, sizeof int8_small_mem, model, len, &scenes, out_small);
    fclose(out_int8);
    fclose(out_small);

    CHECK(len == (size_t)tpcn_test_model_len && memcmp(model, tpcn_test_model, len) == 0);
    CHECK_STATUS(tpcn_engine_init(engine_a_mem, sizeof engine_a_mem, model, len, &a), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_engine_init(mem_b, TPCN_ENGINE_SIZE, tpcn_test_model, tpcn_test_model_len, &b), TPCN_STATUS_OK);
    if (!a || !b) return 1;
    {
        uint32_t has = 7;
        CHECK_STATUS(tpcn_engine_has_probabilities(a, &has), TPCN_STATUS_OK);
        printf("probabilities %u\n", (unsigned)has);
    }
    /* engine B in a second thread (its own memory, the embedded blob), concurrently with engine A here */
    worker.e = b;
    worker.scenes = &scenes;
    worker.out = out_copies;
    worker.checks = worker.failures = 0;
    CHECK(pthread_create(&thread, NULL, run_worker, &worker) == 0);
    /* engine A: every scene, then every scene again in reverse order (one engine, reused) */
    for (i = 0; i < 2 * scenes.n; i++) {
        const test_scene *sc = &scenes.scenes[i < scenes.n ? i : 2 * scenes.n - 1 - i];
        tpcn_scene_arrays arrays = scene_arrays(sc);
        size_t ni = 0, np = 0;
        if (i % 2 == 0)
            CHECK_STATUS(tpcn_scene_set(a, &arrays), TPCN_STATUS_OK);
        else
            CHECK_STATUS(add_scene(a, sc), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_scene_count(a, &ni, &np), TPCN_STATUS_OK);
        CHECK(ni == sc->n_instances && np == sc->n_points);
        CHECK_STATUS(tpcn_predict(a), TPCN_STATUS_OK);
        print_result(out_views, a, sc->id, 0);
    }
    CHECK(pthread_join(thread, NULL) == 0);
    g_passed += worker.checks;
    g_failed += worker.failures;
    /* the error tests reuse engine A after the fixture scenes; it still predicts afterwards */
    test_scene_errors(a);
    test_scene_set_error_empties_scene(a);
    test_misaligned_message_names_argument(a);
    test_input_contract(a);
    if (scenes.n > 0) test_probabilities(argv[3], &scenes.scenes[0]);
    {
        tpcn_scene_arrays arrays = scene_arrays(&scenes.scenes[0]);
        CHECK_STATUS(tpcn_scene_set(a, &arrays), TPCN_STATUS_OK);
        CHECK_STATUS(tpcn_predict(a), TPCN_STATUS_OK);
    }
    CHECK_STATUS(tpcn_engine_deinit(a), TPCN_STATUS_OK);
    CHECK_STATUS(tpcn_engine_deinit(b), TPCN_STATUS_OK);
    fclose(out_views);
    fclose(out_copies);
    free(mem_b);
    free(model);
    free_scenes(&scenes);
    printf("c_api: %d passed, %d failed\n", g_passed, g_failed);
    return g_failed == 0 ? 0 : 1;
}
