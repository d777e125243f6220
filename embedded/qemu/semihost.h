/* Minimal ARM semihosting for QEMU (-semihosting-config enable=on,target=native).
 * No newlib stdio: output goes through SYS_WRITE0 from a small line buffer,
 * numbers through the tiny formatters below. */
#ifndef SEMIHOST_H
#define SEMIHOST_H

#include <stdint.h>

void sh_puts(const char *s);        /* buffered; flushed at '\n' and by sh_flush */
void sh_putc(char c);
void sh_flush(void);
void sh_put_int(long v);
void sh_put_uint(unsigned long v);
void sh_put_hex(uint32_t v);         /* 0x%08x */
void sh_put_float(float v, int sig); /* d.ddde+XX with sig significant digits (1..9) */
void sh_put_fixed(float v, int decimals); /* ddd.dd, |v| < 2^31 */

/* Host files (QEMU: files of the host, relative to its working directory).  mode: 1 = "rb",
 * 5 = "wb".  sh_open returns a handle or -1; the others 0 on success, -1 on failure. */
int sh_open(const char *path, int mode);
int sh_close(int fd);
int sh_read_all(int fd, void *buf, unsigned n);
int sh_write_all(int fd, const void *buf, unsigned n);

/* Exit QEMU with status `code` (SYS_EXIT_EXTENDED, ADP_Stopped_ApplicationExit).
 * qemu-system-arm's own exit status is then `code` (mod 256). */
void sh_exit(int code) __attribute__((noreturn));

#endif
