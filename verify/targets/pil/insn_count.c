/**
 * @file insn_count.c
 * @brief QEMU TCG plugin: counts the guest instructions executed from each execution
 *        of address START (inclusive) to the next execution of address STOP (exclusive).
 *
 * Built with the host compiler by verify/pil/build.py:
 *   gcc -O2 -shared -fPIC -fvisibility=hidden insn_count.c -o insn_count.so
 * and loaded as
 *   qemu-system-arm ... -plugin insn_count.so,start=0x...,stop=0x...,out=FILE
 * With START the entry of <prefix>_step and STOP the return address after its one
 * call site, each line of FILE is the instruction count of one step call (the
 * step's own instructions and everything it calls, e.g. libgcc's soft-float
 * routines), and the last line is "end N" with N the number of counts written.
 *
 * Counting is per translation block: a block is taken as executed whole once it
 * starts (no exception can cut a block short inside the step, which raises none);
 * START or STOP inside a block counts the block from or up to that instruction.
 *
 * With pcs=FILE the plugin also writes, at exit, the address of every instruction of
 * every block that executed at least once (one hexadecimal address a line): the
 * target's own statement coverage, mapped to source lines through the image's DWARF
 * line table by verify/targets/pil/lines.py.
 */
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "qemu_plugin_api.h"

QEMU_PLUGIN_EXPORT int qemu_plugin_version = QEMU_PLUGIN_VERSION;

typedef struct block {
    uint64_t n;    /* instructions in the block */
    int64_t start; /* index of START in the block, or -1 */
    int64_t stop;  /* index of STOP in the block, or -1 */
    int executed;  /* the block ran at least once (pcs=) */
    uint64_t *addrs;   /* the instructions' addresses (pcs=), else NULL */
    struct block *next; /* every block translated, for the exit report (pcs=) */
} block_t;

static const char *pcs_path;
static block_t *all_blocks;

static uint64_t start_addr;
static uint64_t stop_addr;
static FILE *out;
static int active;
static uint64_t count;
static uint64_t n_counts;
static uint64_t n_nested;

static void emit(void)
{
    (void)fprintf(out, "%" PRIu64 "\n", count);
    ++n_counts;
    active = 0;
}

static void on_exec(unsigned int vcpu_index, void *userdata)
{
    block_t *b = userdata;
    (void)vcpu_index;
    b->executed = 1;
    if (active) {
        if (b->stop >= 0) {
            count += (uint64_t)b->stop;
            emit();
            if (b->start > b->stop) {
                active = 1;
                count = b->n - (uint64_t)b->start;
            }
        } else {
            if (b->start >= 0) {
                ++n_nested;
            }
            count += b->n;
        }
    } else if (b->start >= 0) {
        active = 1;
        if (b->stop > b->start) {
            count = (uint64_t)(b->stop - b->start);
            emit();
        } else {
            count = b->n - (uint64_t)b->start;
        }
    }
}

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    size_t i, n = qemu_plugin_tb_n_insns(tb);
    block_t *b = malloc(sizeof *b);
    (void)id;
    if (b == NULL) {
        qemu_plugin_outs("insn_count: out of memory\n");
        abort();
    }
    b->n = n;
    b->start = -1;
    b->stop = -1;
    b->executed = 0;
    b->addrs = NULL;
    b->next = NULL;
    if (pcs_path != NULL) {
        b->addrs = malloc(n * sizeof *b->addrs + 1u);
        if (b->addrs == NULL) {
            qemu_plugin_outs("insn_count: out of memory\n");
            abort();
        }
        b->next = all_blocks;
        all_blocks = b;
    }
    for (i = 0; i < n; ++i) {
        uint64_t a = qemu_plugin_insn_vaddr(qemu_plugin_tb_get_insn(tb, i));
        if (b->addrs != NULL) {
            b->addrs[i] = a;
        }
        if (a == start_addr) {
            b->start = (int64_t)i;
        }
        if (a == stop_addr) {
            b->stop = (int64_t)i;
        }
    }
    qemu_plugin_register_vcpu_tb_exec_cb(tb, on_exec, QEMU_PLUGIN_CB_NO_REGS, b);
}

static void on_atexit(qemu_plugin_id_t id, void *userdata)
{
    (void)id;
    (void)userdata;
    if (out != NULL) {
        if (n_nested != 0) {
            (void)fprintf(out, "nested %" PRIu64 "\n", n_nested);
        }
        if (active) {
            (void)fprintf(out, "unfinished %" PRIu64 "\n", count);
        }
        (void)fprintf(out, "end %" PRIu64 "\n", n_counts);
        (void)fclose(out);
        out = NULL;
    }
    if (pcs_path != NULL) {
        FILE *pcs = fopen(pcs_path, "w");
        const block_t *b;
        if (pcs == NULL) {
            return; /* no file: the caller reports the missing coverage */
        }
        for (b = all_blocks; b != NULL; b = b->next) {
            uint64_t i;
            for (i = 0; b->executed && i < b->n; ++i) {
                (void)fprintf(pcs, "%" PRIx64 "\n", b->addrs[i]);
            }
        }
        (void)fprintf(pcs, "end\n");
        (void)fclose(pcs);
    }
}

static int parse(const char *arg, const char *key, const char **value)
{
    size_t k = strlen(key);
    if (strncmp(arg, key, k) == 0 && arg[k] == '=') {
        *value = arg + k + 1;
        return 1;
    }
    return 0;
}

QEMU_PLUGIN_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc, char **argv)
{
    const char *v, *path = NULL;
    int i, have_start = 0, have_stop = 0;
    (void)info;
    for (i = 0; i < argc; ++i) {
        char *end = NULL;
        if (parse(argv[i], "start", &v)) {
            start_addr = strtoull(v, &end, 0);
            have_start = end != v && *end == '\0';
        } else if (parse(argv[i], "stop", &v)) {
            stop_addr = strtoull(v, &end, 0);
            have_stop = end != v && *end == '\0';
        } else if (parse(argv[i], "out", &v)) {
            path = v;
        } else if (parse(argv[i], "pcs", &v)) {
            pcs_path = v;
        } else {
            (void)fprintf(stderr, "insn_count: unknown argument %s\n", argv[i]);
            return -1;
        }
    }
    if (!have_start || !have_stop || path == NULL) {
        (void)fprintf(stderr, "insn_count: needs start=ADDR,stop=ADDR,out=FILE\n");
        return -1;
    }
    out = fopen(path, "w");
    if (out == NULL) {
        (void)fprintf(stderr, "insn_count: cannot open %s\n", path);
        return -1;
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
    qemu_plugin_register_atexit_cb(id, on_atexit, NULL);
    return 0;
}
