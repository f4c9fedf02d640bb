/*
 * Shared by the C11 and C++17 tests (valid in both languages): reading files and the flat scene dump that
 * ffi_tests/src/lib.rs writes, printing a prediction in the text format the Rust test compares bit for bit,
 * and a tiny check counter.
 */
#ifndef TPCN_TEST_COMMON_H
#define TPCN_TEST_COMMON_H

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "tpcn.h"

static int g_passed = 0, g_failed = 0;

#define CHECK(cond)                                                                                                  \
    do {                                                                                                             \
        if (cond) {                                                                                                  \
            g_passed++;                                                                                              \
        } else {                                                                                                     \
            g_failed++;                                                                                              \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond);                                 \
        }                                                                                                            \
    } while (0)

#define CHECK_STATUS(expr, want)                                                                                     \
    do {                                                                                                             \
        tpcn_status got_ = (expr);                                                                                   \
        if (got_ == (want)) {                                                                                        \
            g_passed++;                                                                                              \
        } else {                                                                                                     \
            g_failed++;                                                                                              \
            fprintf(stderr, "%s:%d: %s returned %d (%s), expected %s\n", __FILE__, __LINE__, #expr, (int)got_,      \
                    tpcn_status_str(got_), #want);                                                                   \
        }                                                                                                            \
    } while (0)

/* One scene of the dump, as struct-of-arrays (what tpcn_scene_set takes). */
typedef struct test_scene {
    int64_t id;
    size_t n_instances;
    uint8_t *kinds;
    int64_t *tracks;
    uint32_t *lengths;
    size_t n_points;
    double *x;
    double *y;
    int32_t *frames;
} test_scene;

typedef struct test_scenes {
    size_t n;
    test_scene *scenes;
} test_scenes;

/* The whole file; NULL on failure. */
static inline unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    unsigned char *buf = NULL;
    long n;
    if (!f) return NULL;
    if (fseek(f, 0, SEEK_END) == 0 && (n = ftell(f)) >= 0 && fseek(f, 0, SEEK_SET) == 0) {
        buf = (unsigned char *)malloc((size_t)n + 1);
        if (buf && fread(buf, 1, (size_t)n, f) != (size_t)n) {
            free(buf);
            buf = NULL;
        }
        *len = (size_t)n;
    }
    fclose(f);
    return buf;
}

static inline double bits_to_double(uint64_t b) {
    double d;
    memcpy(&d, &b, sizeof d);
    return d;
}

/* Reads the dump written by `scene_dump` (ffi_tests/src/lib.rs); 0 on success. */
static inline int read_scenes(const char *path, test_scenes *out) {
    FILE *f = fopen(path, "r");
    size_t s, i, p;
    if (!f) return -1;
    out->n = 0;
    out->scenes = NULL;
    if (fscanf(f, " scenes %zu", &out->n) != 1) goto fail;
    out->scenes = (test_scene *)calloc(out->n ? out->n : 1, sizeof(test_scene));
    if (!out->scenes) goto fail;
    for (s = 0; s < out->n; s++) {
        test_scene *sc = &out->scenes[s];
        size_t cap = 64, used = 0;
        if (fscanf(f, " scene %" SCNd64 " %zu", &sc->id, &sc->n_instances) != 2) goto fail;
        sc->kinds = (uint8_t *)malloc(sc->n_instances + 1);
        sc->tracks = (int64_t *)malloc((sc->n_instances + 1) * sizeof(int64_t));
        sc->lengths = (uint32_t *)malloc((sc->n_instances + 1) * sizeof(uint32_t));
        sc->x = (double *)malloc(cap * sizeof(double));
        sc->y = (double *)malloc(cap * sizeof(double));
        sc->frames = (int32_t *)malloc(cap * sizeof(int32_t));
        if (!sc->kinds || !sc->tracks || !sc->lengths || !sc->x || !sc->y || !sc->frames) goto fail;
        for (i = 0; i < sc->n_instances; i++) {
            unsigned kind;
            size_t n;
            if (fscanf(f, " inst %u %" SCNd64 " %zu", &kind, &sc->tracks[i], &n) != 3) goto fail;
            sc->kinds[i] = (uint8_t)kind;
            sc->lengths[i] = (uint32_t)n;
            for (p = 0; p < n; p++) {
                uint64_t xb, yb;
                int32_t fr;
                if (used == cap) {
                    cap *= 2;
                    sc->x = (double *)realloc(sc->x, cap * sizeof(double));
                    sc->y = (double *)realloc(sc->y, cap * sizeof(double));
                    sc->frames = (int32_t *)realloc(sc->frames, cap * sizeof(int32_t));
                    if (!sc->x || !sc->y || !sc->frames) goto fail;
                }
                if (fscanf(f, " %" SCNx64 " %" SCNx64 " %" SCNd32, &xb, &yb, &fr) != 3) goto fail;
                sc->x[used] = bits_to_double(xb);
                sc->y[used] = bits_to_double(yb);
                sc->frames[used] = fr;
                used++;
            }
        }
        sc->n_points = used;
    }
    fclose(f);
    return 0;
fail:
    fclose(f);
    return -1;
}

static inline void free_scenes(test_scenes *s) {
    size_t i;
    for (i = 0; i < s->n && s->scenes; i++) {
        free(s->scenes[i].kinds);
        free(s->scenes[i].tracks);
        free(s->scenes[i].lengths);
        free(s->scenes[i].x);
        free(s->scenes[i].y);
        free(s->scenes[i].frames);
    }
    free(s->scenes);
    s->scenes = NULL;
    s->n = 0;
}

/* The scene as a tpcn_scene_arrays view. */
static inline tpcn_scene_arrays scene_arrays(const test_scene *sc) {
    tpcn_scene_arrays a;
    a.n_instances = sc->n_instances;
    a.kinds = sc->kinds;
    a.tracks = sc->tracks;
    a.lengths = sc->lengths;
    a.n_points = sc->n_points;
    a.x = sc->x;
    a.y = sc->y;
    a.frames = sc->frames;
    return a;
}

/* Adds the scene instance by instance; returns the first failing status. */
static inline tpcn_status add_scene(tpcn_engine *e, const test_scene *sc) {
    size_t i, start = 0;
    tpcn_status s = tpcn_scene_clear(e);
    for (i = 0; i < sc->n_instances && s == TPCN_STATUS_OK; i++) {
        size_t index = (size_t)-1;
        s = tpcn_scene_add(e, sc->kinds[i], sc->tracks[i], sc->x + start, sc->y + start, sc->frames + start,
                           sc->lengths[i], &index);
        if (s == TPCN_STATUS_OK && index != i) s = TPCN_STATUS_INDEX_OUT_OF_RANGE;
        start += sc->lengths[i];
    }
    return s;
}

static inline uint32_t float_bits(float v) {
    uint32_t b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static inline uint64_t double_bits(double v) {
    uint64_t b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static inline void print_counters(FILE *out, int64_t id, size_t n, const tpcn_counters *c) {
    fprintf(out,
            "scene %" PRId64 " agents %zu used %" PRIu64 " cropped %" PRIu64 " instances %" PRIu64
            " voxels %" PRIu64 " %" PRIu64 " %" PRIu64 " %" PRIu64 " neighbours %" PRIu64 " %" PRIu64 " %" PRIu64
            " %" PRIu64 "\n",
            id, n, c->points_used, c->points_cropped, c->instances, c->voxels[0], c->voxels[1], c->voxels[2],
            c->voxels[3], c->neighbours[0], c->neighbours[1], c->neighbours[2], c->neighbours[3]);
}

/* One agent line: track, instance, K, the K displacements, the K probabilities and K*T*2 world coordinates as
 * IEEE bits. */
static inline void print_agent(FILE *out, int64_t track, uint32_t instance, uint32_t modes, const float *disp,
                               const float *prob, const double *world) {
    uint32_t k;
    size_t i;
    fprintf(out, "agent %" PRId64 " %u %u disp", track, (unsigned)instance, (unsigned)modes);
    for (k = 0; k < modes; k++) fprintf(out, " %08" PRIx32, float_bits(disp[k]));
    fprintf(out, " prob");
    for (k = 0; k < modes; k++) fprintf(out, " %08" PRIx32, float_bits(prob[k]));
    fprintf(out, " world");
    for (i = 0; i < (size_t)modes * TPCN_HORIZON * 2; i++) fprintf(out, " %016" PRIx64, double_bits(world[i]));
    fprintf(out, "\n");
}

#endif /* TPCN_TEST_COMMON_H */
