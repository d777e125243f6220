"""``[controller] implementation = "qemu"``: the Cortex-M4F build of the firmware under QEMU in
lock-step with the host plant (issue 17, the hardware-in-the-loop rehearsal;
docs/firmware-in-the-loop.md).

:class:`QemuImplementation` is an implementation of :mod:`wipcas.sim.sampled`'s loop
(``reset``, ``reference``, ``adaptive``, ``step``, ``counters``), driven by its Python loop
:func:`wipcas.sim.sampled.run_python`.  The host integrates the plant (the same RK4 step as
every firmware run).  The target runs ``wip_init``, the generated reference and ``wip_step``.
Each sample is one request and one reply over semihosting (``embedded/qemu/wip_hil.c``
describes the protocol), so the measurement of sample k is the host plant integrated with
the torque the target returned for sample k-1.  ``wip_step``'s instructions are counted on
the target (``-icount shift=0``) and reported per step in the metrics
(``qemu_instructions_per_step``).

The ELF is built with ``arm-none-eabi-gcc`` (``-mcpu=cortex-m4 -mthumb -mfloat-abi=hard
-mfpu=fpv4-sp-d16 -O2``, newlib-nano) from the firmware kit (:mod:`wipcas.cgen.sil`) and the
bare-metal support of the source tree's ``embedded/qemu/``. It is cached in the compile
cache under a key of its sources and flags.  It needs ``arm-none-eabi-gcc``,
``qemu-system-arm`` and a source checkout; without them a run stops with one line naming
the option.  QEMU runs about 2,000 samples a few seconds: a rehearsal for short scenarios,
not for studies.
"""
from __future__ import annotations

import hashlib
import os
import select
import shutil
import struct
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from wipcas.base.errors import UsageError
from wipcas.cgen.sil import firmware_kit
from wipcas.sim import compiler, sampled
from wipcas.sim.scenario import Precision, Scenario

__all__ = ["QemuImplementation", "qemu_implementation", "SUPPORT_DIR", "ARM_FLAGS"]

#: embedded/qemu/ of the source tree: startup code, semihosting, SysTick counting, linker script
SUPPORT_DIR = Path(__file__).resolve().parents[2] / "embedded" / "qemu"
SUPPORT = ("startup.c", "semihost.c", "semihost.h", "icount.c", "icount.h", "wip_hil.c",
           "qemu_reference.c", "mps2_an386.ld")
ARM_FLAGS = ("-std=c99", "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16",
             "-O2", "-ffunction-sections", "-fdata-sections", "-fno-tree-loop-distribute-patterns")
OPTION = "controller.implementation = 'qemu'"
#: seconds a reply may take (QEMU is at most a few ms per sample)
REPLY_TIMEOUT_S = 60.0
MAGIC = 0x48504957


def _tool(name: str, env: str) -> str:
    path = shutil.which(os.environ.get(env, name))
    if path is None:
        raise UsageError(f"{OPTION} needs {name} (not found on PATH; ${env} may name it): "
                         "install gcc-arm-none-eabi, libnewlib-arm-none-eabi and qemu-system-arm "
                         "(as `make embedded` does), or use implementation = 'firmware'")
    return path


def _elf(scenario: Scenario, precision: Precision, armcc: str) -> Path:
    """The cached ELF of the firmware kit for ``precision`` (built if missing)."""
    missing = [n for n in SUPPORT if not (SUPPORT_DIR / n).is_file()]
    if missing:
        raise UsageError(f"{OPTION} needs the source tree's embedded/qemu/ ({SUPPORT_DIR}: "
                         f"missing {', '.join(missing)}); run it from a wipcas checkout")
    sfx = "_f32" if precision is Precision.SINGLE else ""
    kit = dict(firmware_kit(scenario).files)
    files = {n: t for n, t in kit.items()
             if n.endswith(".h") or n in ("wip_firmware.c", f"wip_controller_step{sfx}.c",
                                          f"wip_reference{sfx}.c")}
    for n in SUPPORT:
        files[n] = (SUPPORT_DIR / n).read_text(encoding="ascii")
    flags = (*ARM_FLAGS, f"-DWIP_SINGLE={1 if precision is Precision.SINGLE else 0}")
    h = hashlib.sha256()
    for n in sorted(files):
        h.update(n.encode() + b"\0" + files[n].encode() + b"\0")
    h.update(" ".join(flags).encode() + b"\0" + armcc.encode())
    try:
        elf = compiler.cache_dir() / f"wip_hil_{precision.value}_{h.hexdigest()[:20]}.elf"
        if elf.is_file():
            return elf
        with tempfile.TemporaryDirectory(dir=elf.parent, prefix=".hil-") as tmp:
            for n, t in files.items():
                Path(tmp, n).write_text(t, encoding="ascii")
            srcs = sorted(n for n in files if n.endswith(".c"))
            cmd = [armcc, *flags, "-I.", *srcs, "-nostartfiles", "-T", "mps2_an386.ld",
                   "--specs=nano.specs", "-Wl,--gc-sections", "-lm", "-o", "wip_hil.elf"]
            try:
                p = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=300)
            except subprocess.TimeoutExpired:
                raise UsageError(f"{OPTION}: arm-none-eabi-gcc took over 300 s") from None
            if p.returncode != 0:
                first = (p.stderr.strip().splitlines() or ["(no output)"])[0]
                raise UsageError(f"{OPTION}: arm-none-eabi-gcc failed: {first}")
            os.replace(Path(tmp, "wip_hil.elf"), elf)
        return elf
    except OSError as err:
        raise UsageError(f"{OPTION}: compile cache: {err}") from None


class QemuImplementation:
    """The firmware on QEMU's mps2-an386 (Cortex-M4F), one request per call (see the module
    docstring).  ``close()`` ends QEMU; :func:`wipcas.sim.run.simulate` calls it."""

    name = "firmware"

    def __init__(self, scenario: Scenario):
        self.precision = Precision.parse(scenario.precision, "controller.precision")
        self.qemu = _tool("qemu-system-arm", "WIPCAS_QEMU")
        self.elf = _elf(scenario, self.precision, _tool("arm-none-eabi-gcc", "WIPCAS_ARMCC"))
        self.values = np.ascontiguousarray(sampled.config_values(scenario), dtype=float)
        self.names = sampled.FirmwareImplementation(scenario, precision=self.precision)  # names only
        self.proc = None
        self.tmp = None
        self.instructions: list[int] = []

    # ------------------------------------------------------------------ the link
    def _start(self):
        self.close()
        self.tmp = tempfile.mkdtemp(prefix="wipcas-hil-")
        to_fw, from_fw = Path(self.tmp, "to_fw"), Path(self.tmp, "from_fw")
        os.mkfifo(to_fw)
        os.mkfifo(from_fw)
        self.proc = subprocess.Popen(
            [self.qemu, "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none",
             "-semihosting-config", "enable=on,target=native", "-icount", "shift=0",
             "-kernel", str(self.elf)],
            cwd=self.tmp, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, start_new_session=True)
        self.fd_in = os.open(from_fw, os.O_RDONLY | os.O_NONBLOCK)   # never blocks
        deadline = time.monotonic() + REPLY_TIMEOUT_S
        while True:                      # the write end opens once the target reads to_fw
            try:
                self.fd_out = os.open(to_fw, os.O_WRONLY | os.O_NONBLOCK)
                break
            except OSError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    self._die("did not open to_fw")
                time.sleep(0.01)
        os.set_blocking(self.fd_out, True)
        magic, nbytes, self.n_a, n_fields, self.ipt = struct.unpack("<Iiiid", self._read(24))
        want = 4 if self.precision is Precision.SINGLE else 8
        if magic != MAGIC or nbytes != want or n_fields != len(self.values):
            self._die(f"unexpected hello (magic {magic:#x}, {nbytes}-byte reals, {n_fields} fields)")

    def _die(self, what: str):
        out = ""
        if self.proc is not None:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, 9)
            try:
                out = self.proc.communicate(timeout=5)[0].decode(errors="replace").strip()
            except subprocess.TimeoutExpired:
                pass
        self.close()
        raise UsageError(f"{OPTION}: the firmware under QEMU {what}"
                         + (f" (QEMU: {out.splitlines()[-1]})" if out else ""))

    def _read(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            r, _, _ = select.select([self.fd_in], [], [], REPLY_TIMEOUT_S)
            if not r:
                self._die(f"sent no reply in {REPLY_TIMEOUT_S:g} s")
            chunk = os.read(self.fd_in, n - len(data))
            if not chunk:
                if self.proc.poll() is not None:
                    self._die(f"exited with status {self.proc.returncode}")
                time.sleep(0.001)        # no writer yet
            data += chunk
        return data

    def _ask(self, request: bytes, n_reply: int) -> bytes:
        try:
            os.write(self.fd_out, request)
        except OSError as err:
            self._die(f"took no request ({err.strerror})")
        return self._read(n_reply)

    def close(self):
        """End QEMU (request 'Q', then kill after 5 s) and remove the pipes."""
        if self.proc is not None:
            try:
                if self.proc.poll() is None:
                    try:
                        os.write(self.fd_out, b"Q")
                    except OSError:
                        pass
                    self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, 9)
                self.proc.wait()
            finally:
                for fd in ("fd_in", "fd_out"):
                    if getattr(self, fd, None) is not None:
                        try:
                            os.close(getattr(self, fd))
                        except OSError:
                            pass
                        setattr(self, fd, None)
                if self.proc.stdout is not None:
                    self.proc.stdout.close()
                self.proc = None
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None

    def __del__(self):
        try:
            self.close()
        except Exception:        # interpreter shutdown
            pass

    # ------------------------------------------------------------------ the implementation
    def reset(self) -> int:
        """Start QEMU and send the run's configuration (wip_init); its status."""
        self._start()
        self.instructions = []
        n = len(self.values)
        st, bad = struct.unpack("<ii", self._ask(b"C" + struct.pack(f"<i{n}d", n, *self.values), 8))
        self.bad_field = self.names.lib.wip_config_field_name(bad).decode()
        return int(st)

    def reference(self, t: float) -> np.ndarray:
        """The target's reference ref[7] at ``t`` (s)."""
        return np.array(struct.unpack("<7d", self._ask(b"R" + struct.pack("<d", float(t)), 56)))

    def adaptive(self) -> np.ndarray:
        """The target's adaptive state a."""
        return np.array(struct.unpack(f"<{self.n_a}d", self._ask(b"A", 8 * self.n_a)))

    def step(self, t: float, y: np.ndarray, ref: np.ndarray):
        """One ``wip_step`` on the target: (torques, status); its instructions are kept."""
        req = b"S" + struct.pack("<14d", *np.asarray(y, dtype=float), *np.asarray(ref, dtype=float))
        st, n_instr, t0, t1 = struct.unpack("<iIdd", self._ask(req, 24))
        self.instructions.append(n_instr)
        return np.array([t0, t1]), int(st)

    def counters(self) -> dict:
        """The target's counters: n_steps, n_saturated, n_rejected, n_adaptive_resets."""
        vals = struct.unpack("<4I", self._ask(b"N", 16))
        return dict(zip(("n_steps", "n_saturated", "n_rejected", "n_adaptive_resets"), vals))

    def status_name(self, st: int) -> str:
        """The name of firmware status code ``st``."""
        return self.names.status_name(st)

    def instruction_summary(self) -> dict:
        """Instructions per ``wip_step`` on the target (resolution: one SysTick tick)."""
        v = np.asarray(self.instructions, dtype=float)
        if not len(v):
            return {"n": 0}
        return {"n": int(len(v)), "median": float(np.median(v)), "max": float(v.max()),
                "min": float(v.min()), "instructions_per_tick": float(self.ipt),
                "resolution": f"{self.ipt:g} instructions (one SysTick tick)"}


def qemu_implementation(scenario: Scenario) -> QemuImplementation:
    """The QEMU implementation of ``scenario`` (registered with :mod:`wipcas.sim.sampled`)."""
    return QemuImplementation(scenario)


sampled.set_qemu_factory(qemu_implementation)
