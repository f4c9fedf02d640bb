/* A QEMU TCG plugin that counts the guest instructions a run retires, in total and at marker addresses, and
 * optionally per translated block (a profile). Written against QEMU's documented plugin API, version 1 (QEMU 7.2):
 * the few types and functions it uses are declared here, so no QEMU header is needed.
 *
 * Build: cc -O2 -shared -fPIC -o libinsn.so insn.c
 * Use:   qemu-... -plugin ./libinsn.so,mark=0x4021b2dc,mark=0x...,profile=on ...
 *
 * Arguments (each `key=value`, repeatable where said):
 *   mark=ADDR     (repeatable, hex or decimal) each time a block starting at ADDR is entered, print
 *                 `insn mark ADDR COUNT`, COUNT the instructions retired so far (all vCPUs together; whether it
 *                 includes that block's own few is QEMU's order of the callback and the inline add)
 *   profile=on    at exit print `insn tb VADDR INSNS EXECS` for every translated block run (VADDR its start,
 *                 INSNS its instructions, EXECS its executions; a block translated twice is listed twice)
 * At exit it always prints `insn total COUNT`. Output goes through qemu_plugin_outs, that is QEMU's log: run QEMU
 * with `-d plugin` (and `-D FILE` to send it to a file).
 *
 * Counting: each block adds its instruction count when it is entered (an inline add, no call), so an instruction
 * is counted when its block starts, which is exact for code that leaves a block only at its end (no faults or
 * interrupts inside it; the firmware takes none during a forecast, and its counts repeat exactly from run to run). With several vCPUs (threads under qemu-user) the shared
 * counter is not atomic; the firmware's checker runs one thread at a time. */
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* --- the plugin API (QEMU docs/devel/tcg-plugins.rst, include/qemu/qemu-plugin.h, version 1) --- */
#define QEMU_PLUGIN_EXPORT __attribute__((visibility("default")))
typedef uint64_t qemu_plugin_id_t;
typedef struct qemu_info_t qemu_info_t; /* not read */
struct qemu_plugin_tb;
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
enum qemu_plugin_op { QEMU_PLUGIN_INLINE_ADD_U64 };
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);
void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
void qemu_plugin_register_vcpu_tb_exec_cb(struct qemu_plugin_tb *tb, qemu_plugin_vcpu_udata_cb_t cb,
                                          enum qemu_plugin_cb_flags flags, void *userdata);
void qemu_plugin_register_vcpu_tb_exec_inline(struct qemu_plugin_tb *tb, enum qemu_plugin_op op, void *ptr,
                                              uint64_t imm);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
uint64_t qemu_plugin_tb_vaddr(const struct qemu_plugin_tb *tb);
void qemu_plugin_outs(const char *string);

QEMU_PLUGIN_EXPORT int qemu_plugin_version = 1;

/* --- the counter --- */
#define MAX_MARKS 64

static uint64_t total;
static uint64_t marks[MAX_MARKS];
static int n_marks;
static int profile;

/* one translated block of the profile */
struct tb_rec {
    uint64_t vaddr, insns, execs;
    struct tb_rec *next;
};
static struct tb_rec *recs;

static void on_mark(unsigned int vcpu, void *udata)
{
    char line[96];
    (void)vcpu;
    /* whether this block's own inline add has run yet is QEMU's order: the count may include its few instructions */
    snprintf(line, sizeof line, "insn mark 0x%" PRIx64 " %" PRIu64 "\n", *(uint64_t *)udata, total);
    qemu_plugin_outs(line);
}

static void on_trans(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    uint64_t n = qemu_plugin_tb_n_insns(tb), va = qemu_plugin_tb_vaddr(tb);
    (void)id;
    for (int i = 0; i < n_marks; i++) {
        if (marks[i] == va) {
            qemu_plugin_register_vcpu_tb_exec_cb(tb, on_mark, QEMU_PLUGIN_CB_NO_REGS, &marks[i]);
            break;
        }
    }
    qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &total, n);
    if (profile) {
        struct tb_rec *r = calloc(1, sizeof *r);
        if (r) {
            r->vaddr = va;
            r->insns = n;
            r->next = recs;
            recs = r;
            qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &r->execs, 1);
        }
    }
}

static void at_exit(qemu_plugin_id_t id, void *udata)
{
    char line[96];
    (void)id;
    (void)udata;
    for (struct tb_rec *r = recs; r; r = r->next) {
        if (r->execs) {
            snprintf(line, sizeof line, "insn tb 0x%" PRIx64 " %" PRIu64 " %" PRIu64 "\n", r->vaddr, r->insns,
                     r->execs);
            qemu_plugin_outs(line);
        }
    }
    snprintf(line, sizeof line, "insn total %" PRIu64 "\n", total);
    qemu_plugin_outs(line);
}

QEMU_PLUGIN_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc, char **argv)
{
    (void)info;
    for (int i = 0; i < argc; i++) {
        const char *a = argv[i];
        if (strncmp(a, "mark=", 5) == 0 && n_marks < MAX_MARKS) {
            char *end;
            marks[n_marks] = strtoull(a + 5, &end, 0);
            if (*end != '\0') {
                fprintf(stderr, "insn: bad address in %s\n", a);
                return -1;
            }
            n_marks++;
        } else if (strcmp(a, "profile=on") == 0) {
            profile = 1;
        } else {
            fprintf(stderr, "insn: unknown argument %s\n", a);
            return -1;
        }
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_trans);
    qemu_plugin_register_atexit_cb(id, at_exit, NULL);
    return 0;
}
