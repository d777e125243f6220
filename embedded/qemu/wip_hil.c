/* wip_hil.c: the firmware on the Cortex-M4F (QEMU mps2-an386) in lock-step with a host plant
 * (issue 17, `[controller] implementation = "qemu"`; wipcas.cgen.hil drives it).
 *
 * The host integrates the plant; this program runs what the board runs: wip_init once,
 * then per sample the generated reference and wip_step, each on the target.  The two talk
 * through two host files (named pipes) over semihosting, one request and one reply at a
 * time, so sample k's measurement is the host plant integrated with sample k-1's torque:
 *
 *   "to_fw"   (read here)   requests: one command byte, then its arguments
 *   "from_fw" (written)     replies
 *
 *   at start   reply  int32 magic 'WIPH', sizeof(wip_real), WIP_N_ADAPTIVE,
 *                     WIP_N_CONFIG_FIELDS; double instructions per SysTick tick
 *   'C' n v[n] reply  int32 wip_init's status, ctx.bad_field   (v: wip_config fields, double)
 *   'R' t      reply  double ref[WIP_N_REF]                    (wip_reference[_f32](t))
 *   'S' y ref  reply  int32 status, uint32 instructions of wip_step, double tau[2]
 *   'A'        reply  double a[WIP_N_ADAPTIVE]                 (the adaptive state)
 *   'N'        reply  uint32 n_steps, n_saturated, n_rejected, n_adaptive_resets
 *   'Q'        exit 0
 * Numbers are little-endian, doubles IEEE 754 (rounded to wip_real here).  A request this
 * program cannot read ends it with exit status 2.  Instructions are SysTick ticks times the
 * calibrated ratio (-icount shift=0: 40 per tick, so a resolution of 40 instructions). */
#include <stdint.h>
#include <string.h>
#include "semihost.h"
#include "icount.h"
#include "wip_firmware.h"

/* generated wip_reference[_f32] (qemu_reference.c: its own translation unit, casadi_real) */
void qemu_reference(double t, wip_real ref[WIP_N_REF]);

#define HIL_MAGIC 0x48504957u     /* "WIPH" */

static wip_ctx ctx;
static int fd_in = -1, fd_out = -1;
static unsigned char buf[8 * (WIP_N_CONFIG_FIELDS + WIP_N_ADAPTIVE + 16)];

static void fail(const char *what)
{
    sh_puts("wip_hil: "); sh_puts(what); sh_putc('\n');
    sh_exit(2);
}

static void get(void *p, unsigned n)
{
    if (sh_read_all(fd_in, p, n) != 0)
        fail("request cut short (the host closed to_fw)");
}

static void put(const void *p, unsigned n)
{
    if (sh_write_all(fd_out, p, n) != 0)
        fail("reply not written (the host closed from_fw)");
}

static void put_i32(unsigned char **w, int32_t v) { memcpy(*w, &v, 4); *w += 4; }
static void put_u32(unsigned char **w, uint32_t v) { memcpy(*w, &v, 4); *w += 4; }
static void put_f64(unsigned char **w, double v) { memcpy(*w, &v, 8); *w += 8; }

int main(void)
{
    unsigned char *w;
    double d[2 * WIP_N_STATE];
    wip_real y[WIP_N_STATE], ref[WIP_N_REF], tau[WIP_N_TAU];
    uint32_t t0, t1, overhead;
    float ipt;
    int i;
    icount_init();
    ipt = icount_calibrate();
    t0 = icount_now();
    t1 = icount_now();
    overhead = icount_ticks(t0, t1);
    fd_in = sh_open("to_fw", 1);
    fd_out = sh_open("from_fw", 5);
    if (fd_in < 0 || fd_out < 0)
        fail("cannot open to_fw / from_fw");
    w = buf;
    put_u32(&w, HIL_MAGIC);
    put_i32(&w, (int32_t)sizeof(wip_real));
    put_i32(&w, WIP_N_ADAPTIVE);
    put_i32(&w, WIP_N_CONFIG_FIELDS);
    put_f64(&w, (double)ipt);
    put(buf, (unsigned)(w - buf));
    for (;;) {
        unsigned char cmd;
        get(&cmd, 1);
        w = buf;
        if (cmd == 'C') {
            int32_t n;
            wip_config cfg;
            double v;
            int st;
            get(&n, 4);
            if (n != WIP_N_CONFIG_FIELDS)
                fail("'C': wrong number of configuration fields");
            get(buf, (unsigned)(8 * n));
            memcpy(&v, buf + 0, 8); cfg.dt = (wip_real)v;
            memcpy(&v, buf + 8, 8); cfg.tau_max = (wip_real)v;
            memcpy(&v, buf + 16, 8); cfg.fall_limit = (wip_real)v;
            memcpy(&v, buf + 24, 8); cfg.input_limit = (wip_real)v;
            for (i = 0; i < WIP_N_C; i++) {
                memcpy(&v, buf + 8 * (WIP_FIELD_C + i), 8);
                cfg.c[i] = (wip_real)v;
            }
            st = wip_init(&ctx, &cfg);
            put_i32(&w, st);
            put_i32(&w, ctx.bad_field);
        } else if (cmd == 'R') {
            double t;
            get(&t, 8);
            qemu_reference(t, ref);
            for (i = 0; i < WIP_N_REF; i++)
                put_f64(&w, (double)ref[i]);
        } else if (cmd == 'S') {
            int st;
            uint32_t ticks;
            get(d, sizeof d);
            for (i = 0; i < WIP_N_STATE; i++)
                y[i] = (wip_real)d[i];
            for (i = 0; i < WIP_N_REF; i++)
                ref[i] = (wip_real)d[WIP_N_STATE + i];
            t0 = icount_now();
            st = wip_step(&ctx, y, ref, tau);
            t1 = icount_now();
            ticks = icount_ticks(t0, t1);
            ticks = ticks > overhead ? ticks - overhead : 0u;
            put_i32(&w, st);
            put_u32(&w, (uint32_t)((float)ticks * ipt + 0.5f));
            put_f64(&w, (double)tau[0]);
            put_f64(&w, (double)tau[1]);
        } else if (cmd == 'A') {
            for (i = 0; i < WIP_N_ADAPTIVE; i++)
                put_f64(&w, (double)ctx.a[i]);
        } else if (cmd == 'N') {
            put_u32(&w, (uint32_t)ctx.n_steps);
            put_u32(&w, (uint32_t)ctx.n_saturated);
            put_u32(&w, (uint32_t)ctx.n_rejected);
            put_u32(&w, (uint32_t)ctx.n_adaptive_resets);
        } else if (cmd == 'Q') {
            sh_close(fd_in);
            sh_close(fd_out);
            return 0;
        } else {
            fail("unknown request");
        }
        put(buf, (unsigned)(w - buf));
    }
}
