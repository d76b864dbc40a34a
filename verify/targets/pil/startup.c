/**
 * @file startup.c
 * @brief Bare-metal start-up for the processor-in-the-loop runs under qemu-system-arm:
 *        a minimal Cortex-M vector table, a reset handler, semihosting argv and exit.
 *
 * Built by verify/pil/build.py together with verify/runner/runner.c (unchanged: its
 * stdio file I/O goes through newlib-nano and librdimon's semihosting), the generated
 * C and a per-machine linker script that defines __stack_top__, __data_load__,
 * __data_start__, __data_end__, __bss_start__, __bss_end__ and end (heap start).
 *
 * The reset handler
 *   1. enables the FPU (CPACR: full access to CP10 and CP11) when the build has one
 *      (__ARM_FP), before any floating-point instruction can run;
 *   2. copies .data from flash and clears .bss;
 *   3. opens the semihosting standard handles (initialise_monitor_handles);
 *   4. splits the semihosting command line (SYS_GET_CMDLINE, the -semihosting-config
 *      arg= values joined by spaces) into argv and calls the runner's main;
 *   5. calls pil_at_exit() (probe.c) and exits QEMU with main's status
 *      (SYS_EXIT_EXTENDED, so the status is kept).
 * Every other exception prints its number on the semihosting console and exits
 * with status PIL_FAULT_STATUS (70 + the exception number).
 */
#include <stddef.h>
#include <stdint.h>

#define SYS_WRITE0 0x04
#define SYS_GET_CMDLINE 0x15
#define SYS_EXIT_EXTENDED 0x20
#define ADP_STOPPED_APPLICATION_EXIT 0x20026
#define PIL_FAULT_STATUS 70
#define PIL_CMDLINE_SIZE 256
#define PIL_MAX_ARGS 8

extern int main(int argc, char **argv);
extern void initialise_monitor_handles(void);
extern void pil_at_exit(void); /* probe.c: prints the step's stack high-water mark */

extern uint32_t __data_load__[];
extern uint32_t __data_start__[];
extern uint32_t __data_end__[];
extern uint32_t __bss_start__[];
extern uint32_t __bss_end__[];
extern uint32_t __stack_top__[];

void pil_reset(void);
void pil_fault(void);

typedef union {
    void (*handler)(void);
    const void *stack;
} pil_vector_t;

/* Initial SP, reset and the 14 system exceptions; no device interrupt is enabled. */
__attribute__((section(".isr_vector"), used))
const pil_vector_t pil_vectors[16] = {
    {.stack = __stack_top__}, {.handler = pil_reset},
    {.handler = pil_fault}, {.handler = pil_fault}, {.handler = pil_fault}, {.handler = pil_fault},
    {.handler = pil_fault}, {.handler = pil_fault}, {.handler = pil_fault}, {.handler = pil_fault},
    {.handler = pil_fault}, {.handler = pil_fault}, {.handler = pil_fault}, {.handler = pil_fault},
    {.handler = pil_fault}, {.handler = pil_fault},
};

static int pil_semihost(int op, void *arg)
{
    register int r0 __asm__("r0") = op;
    register void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* QEMU passes the status on only with the application-exit reason (any other reason exits with 1). */
static void pil_exit(int status) __attribute__((noreturn));
static void pil_exit(int status)
{
    int block[2];
    block[0] = ADP_STOPPED_APPLICATION_EXIT;
    block[1] = status;
    for (;;) {
        (void)pil_semihost(SYS_EXIT_EXTENDED, block);
    }
}

void pil_fault(void)
{
    static char msg[] = "pil: fault, exception 00\n";
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    ipsr &= 0x1ffu;
    msg[22] = (char)('0' + (ipsr / 10u) % 10u);
    msg[23] = (char)('0' + ipsr % 10u);
    (void)pil_semihost(SYS_WRITE0, msg);
    pil_exit(PIL_FAULT_STATUS + (int)ipsr);
}

static int pil_args(char **argv)
{
    static char cmdline[PIL_CMDLINE_SIZE];
    struct {
        char *buf;
        int len;
    } block;
    int argc = 0;
    char *p = cmdline;

    block.buf = cmdline;
    block.len = (int)sizeof cmdline - 1;
    if (pil_semihost(SYS_GET_CMDLINE, &block) != 0) {
        return 0;
    }
    cmdline[(block.len >= 0 && block.len < (int)sizeof cmdline) ? block.len : 0] = '\0';
    while (*p != '\0' && argc < PIL_MAX_ARGS) {
        while (*p == ' ') {
            *p++ = '\0';
        }
        if (*p == '\0') {
            break;
        }
        argv[argc++] = p;
        while (*p != ' ' && *p != '\0') {
            ++p;
        }
    }
    argv[argc] = NULL;
    return argc;
}

void pil_reset(void)
{
    static char *argv[PIL_MAX_ARGS + 1];
    uint32_t *src = __data_load__;
    uint32_t *dst = __data_start__;
    int argc;

#if defined(__ARM_FP)
    *(volatile uint32_t *)0xE000ED88u |= (0xFu << 20); /* CPACR: CP10, CP11 full access */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    while (dst < __data_end__) {
        *dst++ = *src++;
    }
    for (dst = __bss_start__; dst < __bss_end__; ++dst) {
        *dst = 0u;
    }
    initialise_monitor_handles();
    argc = pil_args(argv);
    argc = main(argc, argv);
    pil_at_exit();
    pil_exit(argc);
}
