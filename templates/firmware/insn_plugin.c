/* insn_plugin.c -- QEMU TCG plugin: exact instruction counts between two marker addresses.
 *
 * Part of hybridgen's firmware runner (hybridgen/firmware).  Built for the host:
 *   cc -shared -fPIC -O2 -o libhginsn.so insn_plugin.c
 * and loaded by qemu-system-arm:
 *   -plugin ./libhginsn.so,begin=0xADDR,end=0xADDR,out=FILE
 *
 * Every executed guest instruction adds one to a counter (an inline add emitted with
 * the translated code: deterministic, no sampling).  When the instruction at `begin`
 * executes the counter is latched; when the instruction at `end` executes, the number
 * of instructions since the latch is appended to FILE, one decimal number per line
 * (one line per bracket, in execution order).  The last line is "total N": every
 * instruction the guest executed.  Single vCPU only (the Cortex-M boards have one).
 *
 * The plugin API is declared here rather than taken from <qemu-plugin.h>, which
 * Debian's qemu packages do not ship; these are the version-1 entry points of
 * QEMU's stable plugin ABI (docs/devel/tcg-plugins.rst), unchanged from QEMU 4.2
 * to 8.x.
 */
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
typedef struct qemu_info_t qemu_info_t;
struct qemu_plugin_tb;
struct qemu_plugin_insn;
enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };
enum qemu_plugin_op { QEMU_PLUGIN_INLINE_ADD_U64 };
typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb* tb);
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void* userdata);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void* userdata);

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb* tb);
struct qemu_plugin_insn* qemu_plugin_tb_get_insn(const struct qemu_plugin_tb* tb, size_t idx);
uint64_t qemu_plugin_insn_vaddr(const struct qemu_plugin_insn* insn);
void qemu_plugin_register_vcpu_insn_exec_inline(struct qemu_plugin_insn* insn, enum qemu_plugin_op op, void* ptr,
                                                uint64_t imm);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn* insn, qemu_plugin_vcpu_udata_cb_t cb,
                                            enum qemu_plugin_cb_flags flags, void* userdata);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void* userdata);

__attribute__((visibility("default"))) int qemu_plugin_version = 1;

static uint64_t count, latch, begin_addr = UINT64_MAX, end_addr = UINT64_MAX;
static int open_bracket;
static FILE* out;

static void on_begin(unsigned int vcpu, void* u) {
  (void)vcpu; (void)u;
  latch = count;
  open_bracket = 1;
}

static void on_end(unsigned int vcpu, void* u) {
  (void)vcpu; (void)u;
  if (open_bracket && out) fprintf(out, "%" PRIu64 "\n", count - latch);
  open_bracket = 0;
}

static void on_tb(qemu_plugin_id_t id, struct qemu_plugin_tb* tb) {
  size_t i, n = qemu_plugin_tb_n_insns(tb);
  (void)id;
  for (i = 0; i < n; ++i) {
    struct qemu_plugin_insn* insn = qemu_plugin_tb_get_insn(tb, i);
    uint64_t pc = qemu_plugin_insn_vaddr(insn);
    /* callbacks first, then the count: a bracket holds the instructions from `begin`
     * (excluded) up to `end` (included), identically for every bracket */
    if (pc == begin_addr) qemu_plugin_register_vcpu_insn_exec_cb(insn, on_begin, QEMU_PLUGIN_CB_NO_REGS, NULL);
    if (pc == end_addr) qemu_plugin_register_vcpu_insn_exec_cb(insn, on_end, QEMU_PLUGIN_CB_NO_REGS, NULL);
    qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64, &count, 1);
  }
}

static void on_exit_cb(qemu_plugin_id_t id, void* u) {
  (void)id; (void)u;
  if (out) {
    fprintf(out, "total %" PRIu64 "\n", count);
    fclose(out);
    out = NULL;
  }
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t* info,
                                                                int argc, char** argv) {
  int i;
  (void)info;
  for (i = 0; i < argc; ++i) {
    if (strncmp(argv[i], "begin=", 6) == 0) begin_addr = strtoull(argv[i] + 6, NULL, 0);
    else if (strncmp(argv[i], "end=", 4) == 0) end_addr = strtoull(argv[i] + 4, NULL, 0);
    else if (strncmp(argv[i], "out=", 4) == 0) out = fopen(argv[i] + 4, "w");
    else {
      fprintf(stderr, "hginsn: unknown argument %s (begin=, end=, out=)\n", argv[i]);
      return -1;
    }
  }
  if (!out) {
    fprintf(stderr, "hginsn: out=FILE missing or not writable\n");
    return -1;
  }
  qemu_plugin_register_vcpu_tb_trans_cb(id, on_tb);
  qemu_plugin_register_atexit_cb(id, on_exit_cb, NULL);
  return 0;
}
