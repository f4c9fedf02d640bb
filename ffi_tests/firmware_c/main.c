/*
 * Bare-metal C firmware (docs/EMBEDDED.md, "The C firmware"): the job of ffi_tests/firmware through the C API
 * (include/tpcn.h) and the thumbv7em libtpcn.a, on a Cortex-M4F (QEMU mps2-an386).
 *
 * It initialises an engine (the small int8 engine, TPCN_ENGINE_INT8_SMALL; built with -DTPCN_FW_ENGINE_ANY, the
 * all-precision one) on the linked-in model, forecasts every scene of the linked-in scene dump
 * (docs/EMBEDDED.md, "Scene dump"), then a scene filled to the engine's capacities, and prints the report of the
 * Rust firmware's C API view over semihosting: per scene the counters, an `api` hash (what tpcn_result_counters
 * and tpcn_result_agent return: counters, per agent track, instance, modes, disp, prob and world trajectories, as
 * bits, FNV-1a 64) and a `wval` line per agent and mode (disp and prob as f32 bits, the world trajectory as f64
 * bits), and the stack each tpcn_predict used (stack painting). ffi_tests/firmware/compare.py compares it with the
 * hosted Rust checker's report line by line. The exit status (semihosting SYS_EXIT) is 0 only when every step
 * succeeded.
 *
 * Freestanding: no libc; integers are formatted here, floats printed as their bit patterns.
 */
#include <stddef.h>
#include <stdint.h>

#include "tpcn.h"

/* ---- configuration: the engine kind (the capacities come from tpcn_engine_get_info) ---- */

#if defined(TPCN_FW_ENGINE_ANY)
/* The all-precision engine (tpcn_engine_init): the Rust `tpcn::Engine` at its default capacities, 16 MB; the host
 * checker's float-default configuration (docs/EMBEDDED.md, "Configurations"). */
#define FW_KIND TPCN_ENGINE_ANY
#define FW_CONFIG "float-default"
#define FW_MEMORY_SIZE TPCN_ENGINE_SIZE
#define FW_MEMORY_ALIGN TPCN_ENGINE_ALIGN
#else
/* The small int8 engine: Int8Engine<1024, 128, 1024, 16> and Scene<2048, 128>, under 400 KB; the host checker's
 * int8-small configuration. */
#define FW_KIND TPCN_ENGINE_INT8_SMALL
#define FW_CONFIG "int8-small"
#define FW_MEMORY_SIZE TPCN_INT8_SMALL_ENGINE_SIZE
#define FW_MEMORY_ALIGN TPCN_INT8_SMALL_ENGINE_ALIGN
#endif

/* Most points of one dumped instance (the Rust reader's MAX_INSTANCE_POINTS). */
#define MAX_INSTANCE_POINTS 512u

/* ---- semihosting ---- */

#define SYS_WRITE0 0x04 /* SYS_EXIT is in startup.S */

static void semihost(uint32_t op, const void *arg) {
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
}

/* ---- output: one line buffered, written with SYS_WRITE0 at each newline ---- */

static char line[2048];
static size_t line_len;

static void flush(void) {
    if (line_len > 0) {
        line[line_len] = '\0';
        semihost(SYS_WRITE0, line);
        line_len = 0;
    }
}

static void put_char(char c) {
    if (line_len + 1 >= sizeof line) {
        flush();
    }
    line[line_len++] = c;
    if (c == '\n') {
        flush();
    }
}

static void put_str(const char *s) {
    while (*s != '\0') {
        put_char(*s++);
    }
}

static void put_u64(uint64_t v) {
    char digits[20];
    size_t n = 0;
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    while (n > 0) {
        put_char(digits[--n]);
    }
}

/* `digits` lowercase hex digits, zero-padded (as Rust's {:08x} / {:016x}). */
static void put_hex(uint64_t v, unsigned digits) {
    static const char hex[] = "0123456789abcdef";
    while (digits > 0) {
        digits--;
        put_char(hex[(v >> (4u * digits)) & 0xFu]);
    }
}

static uint32_t f32_bits(float f) {
    uint32_t b;
    __builtin_memcpy(&b, &f, sizeof b);
    return b;
}

static uint64_t f64_bits(double d) {
    uint64_t b;
    __builtin_memcpy(&b, &d, sizeof b);
    return b;
}

/* ---- FNV-1a 64 (the Rust firmware's Fnv) ---- */

static void fnv_bytes(uint64_t *h, const void *p, size_t n) {
    const uint8_t *b = p;
    for (size_t i = 0; i < n; i++) {
        *h ^= b[i];
        *h *= 0x00000100000001b3ull;
    }
}

static void fnv_u64(uint64_t *h, uint64_t v) {
    uint8_t b[8];
    for (unsigned i = 0; i < 8; i++) {
        b[i] = (uint8_t)(v >> (8u * i));
    }
    fnv_bytes(h, b, sizeof b);
}

static void fnv_u32(uint64_t *h, uint32_t v) {
    uint8_t b[4];
    for (unsigned i = 0; i < 4; i++) {
        b[i] = (uint8_t)(v >> (8u * i));
    }
    fnv_bytes(h, b, sizeof b);
}

#define FNV_INIT 0xcbf29ce484222325ull

/* ---- the linked-in data (blobs.S) and the linker script's symbols ---- */

extern const uint8_t tpcn_fw_model[], tpcn_fw_model_end[];
extern const uint8_t tpcn_fw_scenes[], tpcn_fw_scenes_end[];
extern uint32_t __stack_bottom[];

/* The engine memory: zeros, so .bss (no flash). */
static unsigned char engine_mem[FW_MEMORY_SIZE] __attribute__((aligned(FW_MEMORY_ALIGN)));

/* One instance's points while a scene is read or filled. */
static double xs[MAX_INSTANCE_POINTS], ys[MAX_INSTANCE_POINTS];
static int32_t frames[MAX_INSTANCE_POINTS];

/* ---- errors ---- */

static void put_status(tpcn_engine *e, tpcn_status s) {
    tpcn_error_info info;
    put_str(tpcn_status_str(s));
    if (e != NULL && tpcn_engine_last_error(e, &info) == TPCN_STATUS_OK && info.status == s) {
        put_str(" (");
        put_str(info.message);
        put_str(")");
    }
}

/* ---- stack painting (the Rust firmware's probe::Painter) ---- */

#define PATTERN 0x5a17c0deu
#define GAP 256u /* bytes below the stack pointer left unpainted */

static int stack_exhausted;

/* Called through a volatile pointer so that it is a real call below the painter's frame. */
static tpcn_status (*volatile predict_fn)(tpcn_engine *) = tpcn_predict;

/* Paints the free stack [__stack_bottom, sp - GAP), runs tpcn_predict, and returns the bytes of stack it used below
 * this function's frame: the lowest word that no longer holds the pattern. */
static __attribute__((noinline)) size_t predict_measured(tpcn_engine *e, tpcn_status *status) {
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    uintptr_t top = (sp - GAP) & ~(uintptr_t)3;
    uintptr_t bottom = (uintptr_t)__stack_bottom;
    for (uintptr_t a = bottom; a < top; a += 4) {
        *(volatile uint32_t *)a = PATTERN;
    }
    *status = predict_fn(e);
    uintptr_t a = bottom;
    while (a < top && *(volatile uint32_t *)a == PATTERN) {
        a += 4;
    }
    if (a == bottom) {
        stack_exhausted = 1;
    }
    return a >= top ? 0 : (size_t)(sp - a);
}

/* ---- the report of one forecast ---- */

/* Prints the counters as the Rust `scene` line does, without its hash (the C API returns no local trajectories and
 * mode order, which that hash covers). */
static void put_voxels(const uint64_t v[4], const char *open, const char *sep, const char *close) {
    put_str(open);
    for (unsigned b = 0; b < 4; b++) {
        if (b > 0) {
            put_str(sep);
        }
        put_u64(v[b]);
    }
    put_str(close);
}

/* The api hash of the last prediction (lib.rs `api_hash`) and, with `print`, its `wval` lines. */
static tpcn_status api_hash(tpcn_engine *e, size_t scene, int print, const tpcn_counters *c, uint64_t *out) {
    uint64_t h = FNV_INIT;
    fnv_u64(&h, c->points_used);
    fnv_u64(&h, c->points_cropped);
    fnv_u64(&h, c->instances);
    fnv_u64(&h, c->agents);
    for (unsigned b = 0; b < 4; b++) {
        fnv_u64(&h, c->voxels[b]);
    }
    for (unsigned b = 0; b < 4; b++) {
        fnv_u64(&h, c->neighbours[b]);
    }
    size_t n = 0;
    tpcn_status s = tpcn_result_count(e, &n);
    if (s != TPCN_STATUS_OK) {
        return s;
    }
    for (size_t i = 0; i < n; i++) {
        tpcn_agent_view v;
        s = tpcn_result_agent(e, i, &v);
        if (s != TPCN_STATUS_OK) {
            return s;
        }
        fnv_u64(&h, (uint64_t)v.track);
        fnv_u64(&h, v.instance);
        fnv_u64(&h, v.modes);
        for (uint32_t m = 0; m < v.modes && m < TPCN_MAX_MODES; m++) {
            fnv_u32(&h, f32_bits(v.disp[m]));
            fnv_u32(&h, f32_bits(v.prob[m]));
            if (print) {
                put_str("wval ");
                put_u64(scene);
                put_char(' ');
                put_u64(i);
                put_char(' ');
                put_u64(m);
                put_char(' ');
                put_hex(f32_bits(v.disp[m]), 8);
                put_char(' ');
                put_hex(f32_bits(v.prob[m]), 8);
            }
            for (uint32_t t = 0; t < v.horizon; t++) {
                for (unsigned xy = 0; xy < 2; xy++) {
                    uint64_t bits = f64_bits(v.world[((size_t)m * v.horizon + t) * 2 + xy]);
                    fnv_u64(&h, bits);
                    if (print) {
                        put_char(' ');
                        put_hex(bits, 16);
                    }
                }
            }
            if (print) {
                put_char('\n');
            }
        }
    }
    *out = h;
    return TPCN_STATUS_OK;
}

/* ---- the scene dump reader (docs/EMBEDDED.md, "Scene dump"; the Rust reader's checks) ---- */

typedef struct {
    const uint8_t *at, *end;
} reader;

static int take(reader *r, void *out, size_t n) {
    if ((size_t)(r->end - r->at) < n) {
        return 0;
    }
    __builtin_memcpy(out, r->at, n);
    r->at += n;
    return 1;
}

/* Little-endian fields, assembled byte by byte (the target is little-endian too, but this does not rely on it). */
static int read_u64(reader *r, uint64_t *v) {
    uint8_t b[8];
    if (!take(r, b, 8)) {
        return 0;
    }
    *v = 0;
    for (unsigned i = 0; i < 8; i++) {
        *v |= (uint64_t)b[i] << (8u * i);
    }
    return 1;
}

static int read_u32(reader *r, uint32_t *v) {
    uint8_t b[4];
    if (!take(r, b, 4)) {
        return 0;
    }
    *v = (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
    return 1;
}

static int read_f64(reader *r, double *v) {
    uint64_t bits;
    if (!read_u64(r, &bits)) {
        return 0;
    }
    __builtin_memcpy(v, &bits, sizeof *v);
    return 1;
}

static int fail(const char *what, size_t scene, int has_scene) {
    put_str("error: scene dump: ");
    put_str(what);
    if (has_scene) {
        put_str(" in scene ");
        put_u64(scene);
    }
    put_char('\n');
    return 0;
}

/* ---- the capacity scene (lib.rs `fill_capacity`, the same points in the same order) ---- */

static size_t isqrt(size_t n) {
    size_t r = 0;
    while ((r + 1) * (r + 1) <= n) {
        r++;
    }
    return r;
}

static tpcn_status fill_capacity(tpcn_engine *e, size_t points, size_t instances, size_t agents, size_t cells,
                                 double spacing) {
    tpcn_status s = tpcn_scene_clear(e);
    if (s != TPCN_STATUS_OK) {
        return s;
    }
    size_t max_cells = points > 1 ? points : 1;
    cells = cells < 1 ? 1 : (cells > max_cells ? max_cells : cells);
    size_t side = isqrt(cells) + 1;
    size_t lanes = instances > agents ? instances - agents : 0;
    lanes = lanes > 1 ? lanes : 1;
    size_t lane_points = points > 20 * agents ? points - 20 * agents : 0;
    size_t k = 0;
    for (size_t a = 0; a < instances; a++) {
        uint32_t kind;
        size_t n;
        if (a < agents) {
            kind = a == 0 ? TPCN_KIND_TARGET : TPCN_KIND_AGENT;
            n = 20;
        } else {
            size_t l = a - agents;
            kind = TPCN_KIND_LANE;
            n = lane_points / lanes + (l < lane_points % lanes ? 1u : 0u);
        }
        n = n < MAX_INSTANCE_POINTS ? n : MAX_INSTANCE_POINTS;
        for (size_t f = 0; f < n; f++) {
            size_t c = k % cells;
            k++;
            xs[f] = 1000.0 + (double)(c % side) * spacing;
            ys[f] = -500.0 + (double)(c / side) * spacing;
            frames[f] = kind == TPCN_KIND_LANE ? 0 : (int32_t)f;
        }
        s = tpcn_scene_add(e, kind, (int64_t)a, xs, ys, frames, n, NULL);
        if (s != TPCN_STATUS_OK) {
            return s;
        }
    }
    return TPCN_STATUS_OK;
}

/* The model's largest voxel size (the blob's config, docs/FORMAT.md: 4 x f32 at offset 96). */
static float max_voxel_size(const uint8_t *model) {
    float best = 0.0f;
    for (unsigned b = 0; b < 4; b++) {
        const uint8_t *p = model + 96 + 4 * b;
        uint32_t bits = (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
        float v;
        __builtin_memcpy(&v, &bits, sizeof v);
        best = v > best ? v : best;
    }
    return best;
}

/* ---- the run ---- */

static int is_capacity(tpcn_status s) {
    return s == TPCN_STATUS_CAPACITY_POINTS || s == TPCN_STATUS_CAPACITY_INSTANCES ||
           s == TPCN_STATUS_CAPACITY_VOXELS || s == TPCN_STATUS_CAPACITY_AGENTS;
}

static int run(void) {
    size_t model_len = (size_t)(tpcn_fw_model_end - tpcn_fw_model);
    if (tpcn_abi_version() != TPCN_ABI_VERSION || tpcn_engine_size_of(FW_KIND) != FW_MEMORY_SIZE) {
        put_str("error: the library's ABI or engine size is not the header's\n");
        return 0;
    }
    tpcn_engine *e = NULL;
    tpcn_status s = tpcn_engine_init_kind(FW_KIND, engine_mem, sizeof engine_mem, tpcn_fw_model, model_len, &e);
    if (s != TPCN_STATUS_OK) {
        tpcn_error_info info;
        put_str("error: engine init: ");
        put_str(tpcn_status_str(s));
        if (tpcn_model_check_kind(FW_KIND, tpcn_fw_model, model_len, &info) != TPCN_STATUS_OK) {
            put_str(" (");
            put_str(info.message);
            put_str(")");
        }
        put_char('\n');
        return 0;
    }
    tpcn_engine_info cap;
    s = tpcn_engine_get_info(e, &cap);
    if (s != TPCN_STATUS_OK) {
        put_str("error: engine info: ");
        put_status(e, s);
        put_char('\n');
        return 0;
    }
    put_str("config " FW_CONFIG " P ");
    put_u64(cap.max_points);
    put_str(" I ");
    put_u64(cap.max_instances);
    put_str(" V ");
    put_u64(cap.max_voxels);
    put_str(" A ");
    put_u64(cap.max_agents);
    put_str(" scene ");
    put_u64(cap.scene_max_points);
    put_char(' ');
    put_u64(cap.scene_max_instances);
    put_str(" engine_bytes ");
    put_u64(cap.size);
    put_str(" model_bytes ");
    put_u64(model_len);
    put_char('\n');

    reader r = {tpcn_fw_scenes, tpcn_fw_scenes_end};
    uint8_t magic[8];
    static const uint8_t want[8] = {'T', 'P', 'C', 'N', 'S', 'C', 'N', '1'};
    if (!take(&r, magic, 8) || __builtin_memcmp(magic, want, 8) != 0) {
        return fail("bad magic", 0, 0);
    }
    uint32_t count;
    if (!read_u32(&r, &count)) {
        return fail("truncated", 0, 1);
    }
    size_t ok = 0, rejected = 0, peak = 0;
    uint64_t total = FNV_INIT;
    for (size_t sc = 0; sc < count; sc++) {
        uint32_t n_inst;
        if (!read_u32(&r, &n_inst)) {
            return fail("truncated", sc, 1);
        }
        s = tpcn_scene_clear(e);
        if (s != TPCN_STATUS_OK) {
            put_str("error: scene clear: ");
            put_status(e, s);
            put_char('\n');
            return 0;
        }
        tpcn_status added = TPCN_STATUS_OK;
        for (uint32_t inst = 0; inst < n_inst; inst++) {
            uint8_t kind_byte;
            uint64_t track;
            uint32_t n;
            if (!take(&r, &kind_byte, 1) || !read_u64(&r, &track) || !read_u32(&r, &n)) {
                return fail("truncated", sc, 1);
            }
            if (kind_byte > 2) {
                return fail("an instance kind that is not 0, 1 or 2", sc, 1);
            }
            if (n > MAX_INSTANCE_POINTS) {
                return fail("an instance of more than 512 points", sc, 1);
            }
            for (uint32_t p = 0; p < n; p++) {
                uint32_t frame;
                if (!read_f64(&r, &xs[p]) || !read_f64(&r, &ys[p]) || !read_u32(&r, &frame)) {
                    return fail("truncated", sc, 1);
                }
                frames[p] = (int32_t)frame;
            }
            uint32_t kind = kind_byte == 0 ? TPCN_KIND_TARGET : kind_byte == 1 ? TPCN_KIND_AGENT : TPCN_KIND_LANE;
            if (added == TPCN_STATUS_OK) {
                added = tpcn_scene_add(e, kind, (int64_t)track, xs, ys, frames, n, NULL);
            }
        }
        if (added == TPCN_STATUS_SCENE_TOO_MANY_POINTS || added == TPCN_STATUS_SCENE_TOO_MANY_INSTANCES) {
            put_str("scene ");
            put_u64(sc);
            put_str(" rejected: ");
            put_status(e, added);
            put_char('\n');
            rejected++;
            continue;
        }
        if (added != TPCN_STATUS_OK) {
            put_str("error: scene ");
            put_u64(sc);
            put_str(": ");
            put_status(e, added);
            put_char('\n');
            return 0;
        }
        size_t stack = predict_measured(e, &s);
        if (is_capacity(s)) {
            put_str("scene ");
            put_u64(sc);
            put_str(" rejected: ");
            put_status(e, s);
            put_char('\n');
            rejected++;
            continue;
        }
        tpcn_counters c;
        if (s == TPCN_STATUS_OK) {
            s = tpcn_result_counters(e, &c);
        }
        if (s != TPCN_STATUS_OK) {
            put_str("error: scene ");
            put_u64(sc);
            put_str(": predict: ");
            put_status(e, s);
            put_char('\n');
            return 0;
        }
        put_str("scene ");
        put_u64(sc);
        put_str(" points ");
        put_u64(c.points_used);
        put_str(" cropped ");
        put_u64(c.points_cropped);
        put_str(" instances ");
        put_u64(c.instances);
        put_str(" agents ");
        put_u64(c.agents);
        put_voxels(c.voxels, " voxels ", ",", "\n");
        uint64_t h = 0;
        put_str("api scene ");
        put_u64(sc);
        put_char(' ');
        s = api_hash(e, sc, 0, &c, &h);
        if (s != TPCN_STATUS_OK) {
            put_str("\nerror: result: ");
            put_status(e, s);
            put_char('\n');
            return 0;
        }
        put_hex(h, 16);
        put_char('\n');
        (void)api_hash(e, sc, 1, &c, &h);
        fnv_u64(&total, h);
        ok++;
        peak = stack > peak ? stack : peak;
        put_str("stack ");
        put_u64(sc);
        put_char(' ');
        put_u64(stack);
        put_char('\n');
    }
    if (r.at != r.end) {
        return fail("bytes after the last scene", 0, 0);
    }
    put_str("total " FW_CONFIG " scenes ");
    put_u64(ok);
    put_str(" rejected ");
    put_u64(rejected);
    put_str("\napi total ");
    put_hex(total, 16);
    put_char('\n');

    double spacing = 1.25 * (double)max_voxel_size(tpcn_fw_model);
    s = fill_capacity(e, cap.max_points, cap.max_instances, cap.max_agents, cap.max_voxels, spacing);
    if (s != TPCN_STATUS_OK) {
        put_str("error: capacity scene: ");
        put_status(e, s);
        put_char('\n');
        return 0;
    }
    size_t stack = predict_measured(e, &s);
    tpcn_counters c;
    uint64_t h = 0;
    if (s == TPCN_STATUS_OK) {
        s = tpcn_result_counters(e, &c);
    }
    if (s == TPCN_STATUS_OK) {
        s = api_hash(e, 0, 0, &c, &h);
    }
    if (s != TPCN_STATUS_OK) {
        put_str("error: capacity scene forecast: ");
        put_status(e, s);
        put_char('\n');
        return 0;
    }
    size_t full_voxels = cap.max_voxels < cap.max_points ? cap.max_voxels : cap.max_points;
    int full = c.points_used == cap.max_points && c.instances == cap.max_instances && c.agents == cap.max_agents;
    for (unsigned b = 0; b < 4; b++) {
        full = full && c.voxels[b] == full_voxels;
    }
    put_str("capacity points ");
    put_u64(c.points_used);
    put_str(" instances ");
    put_u64(c.instances);
    put_str(" agents ");
    put_u64(c.agents);
    put_voxels(c.voxels, " voxels [", ", ", "]");
    put_voxels(c.neighbours, " neighbours [", ", ", "]");
    put_str(" stack ");
    put_u64(stack);
    put_str("\napi capacity ");
    put_hex(h, 16);
    put_char('\n');
    if (!full) {
        put_str("error: capacity scene: a capacity was not reached\n");
        return 0;
    }
    peak = stack > peak ? stack : peak;
    if (stack_exhausted) {
        put_str("error: the painted stack was used up\n");
        return 0;
    }
    s = tpcn_engine_deinit(e);
    if (s != TPCN_STATUS_OK) {
        put_str("error: deinit: ");
        put_status(NULL, s);
        put_char('\n');
        return 0;
    }
    put_str("stack_peak ");
    put_u64(peak);
    put_str("\ndone ok ");
    put_u64(ok);
    put_str(" rejected ");
    put_u64(rejected);
    put_str(" stack_peak ");
    put_u64(peak);
    put_char('\n');
    return 1;
}

/* Entry from the reset handler (startup.S: FPU on, .data copied, .bss zeroed); 0 on success (the SYS_EXIT status). */
int main(void) {
    put_str("tpcn C firmware ");
    put_str(tpcn_version());
    put_str(" on qemu mps2-an386 (Cortex-M4F)\nview capi\n");
    int ok = run();
    flush();
    return ok ? 0 : 1;
}
