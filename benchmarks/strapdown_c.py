"""The C reference of the strapdown step: ``rins_cal.navigate._nav_kernel`` translated line
by line to C (the same arithmetic, scalar doubles), compiled with ``cc -O3 -march=native``
(without and with floating-point contraction, see :func:`build`) and timed in the same run
as the numba kernel by ``benchmarks/bench_strapdown.py``.

The translation is mechanical (this file reads the kernel's Python source: assignments
become C statements, ``while``/``if``/``else`` blocks braces, ``math.*`` libm calls), so the
C program always runs today's algorithm; the benchmark checks that it ends in the same
state as the numba kernel (bit for bit without contraction, to round-off with it) before it
reports a speed.
"""
from __future__ import annotations

import inspect
import re
import shutil
import subprocess
from pathlib import Path

_HEAD = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
static const double _A = %(A)r, _E2 = %(E2)r, _W = %(W)r;
static const double _C2_3 = 2.0 / 3.0, _C6 = 1.0 / 6.0, _C12 = 1.0 / 12.0, _C24 = 1.0 / 24.0,
    _C48 = 1.0 / 48.0, _C120 = 1.0 / 120.0, _C320 = 1.0 / 320.0, _C384 = 1.0 / 384.0, _C720 = 1.0 / 720.0,
    _C3840 = 1.0 / 3840.0, _C5040 = 1.0 / 5040.0, _C40320 = 1.0 / 40320.0, _C46080 = 1.0 / 46080.0,
    _C362880 = 1.0 / 362880.0, _C645120 = 1.0 / 645120.0;
static inline void qexp_parts(double a2, double *c, double *s) {
    if (a2 < 2.5e-3) {
        *c = 1.0 + a2 * (-0.125 + a2 * (_C384 - a2 * _C46080));
        *s = 0.5 + a2 * (-_C48 + a2 * (_C3840 - a2 * _C645120));
    } else {
        double a = sqrt(a2);
        *c = cos(0.5 * a);
        *s = sin(0.5 * a) / a;
    }
}
static long kernel(const double *dth, const double *dv, long n_smp, double h, double *st, double lat0,
                   double alt, double irm0, double lat_off, double lon_off, double sc_n, double sc_e) {
    long k = 0, upd = 0;
    (void)upd;
    /* the static reference: the kernel's moving-base branches are compiled out */
    const long moving = 0, rstride = 1;
    const double *ref = 0;
    (void)ref;
%(decl)s
%(body)s
    return upd;
}
int main(int argc, char **argv) {
    /* file: 22 doubles (n, h, lat0, alt, irm0, lat_off, lon_off, sc_n, sc_e, state[13]),
       then dtheta (n x 3) and dv (n x 3), row-major */
    FILE *f = fopen(argv[1], "rb");
    int repeat = atoi(argv[2]);
    double hdr[22];
    if (!f || fread(hdr, sizeof(double), 22, f) != 22) return 1;
    long n = (long)hdr[0];
    double *dth = malloc(sizeof(double) * 3 * n), *dv = malloc(sizeof(double) * 3 * n);
    if (fread(dth, sizeof(double), 3 * n, f) != (size_t)(3 * n)) return 1;
    if (fread(dv, sizeof(double), 3 * n, f) != (size_t)(3 * n)) return 1;
    fclose(f);
    double best = 1e300, st[13];
    for (int r = 0; r < repeat; r++) {
        for (int i = 0; i < 13; i++) st[i] = hdr[9 + i];
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        kernel(dth, dv, n, hdr[1], st, hdr[2], hdr[3], hdr[4], hdr[5], hdr[6], hdr[7], hdr[8]);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double dt = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        if (dt < best) best = dt;
    }
    printf("%%.17g", best);
    for (int i = 0; i < 12; i++) printf(" %%.17g", st[i]);
    printf("\n");
    return 0;
}
"""


#: the kernel's integer sample indices (C long, not double)
_INDEX = {"jm", "je"}


def _translate(src: str) -> tuple[str, str]:
    lines = src.split("\n")
    start = next(i for i, ln in enumerate(lines) if ln.strip() == "q0 = st[0]")
    out, names, stack = [], set(), []
    skip_indent = None
    for ln in lines[start:]:
        if not ln.strip():
            continue
        ind = len(ln) - len(ln.lstrip())
        s = ln.strip()
        if s.startswith("return"):
            break
        if skip_indent is not None:
            if ind > skip_indent:
                continue
            skip_indent = None
        while stack and ind <= stack[-1]:
            stack.pop()
            out.append("}")
        if s.startswith("#"):
            out.append("// " + s[1:].strip())
            continue
        s = s.split("  #")[0].rstrip()
        s = s.replace("math.sqrt", "sqrt").replace("math.sin", "sin").replace("math.cos", "cos")
        s = re.sub(r"\babs\(", "fabs(", s)
        s = re.sub(r"\b(dth|dv)\[([^,\]]+), (\d)\]", r"\1[3 * (\2) + \3]", s)   # row-major (n, 3)
        s = re.sub(r"\bref\[([^,\]]+), (\d)\]", r"ref[4 * (\1) + \2]", s)          # row-major (n, 4)
        s = s.replace(" // ", " / ")                      # integer indices: C's division truncates
        if s.startswith("if upd % every"):
            skip_indent = ind
            continue
        if s.startswith("row = ") or s.startswith("st[12]") or s in ("upd = upd0", "row += 1"):
            continue
        if s.startswith(("while ", "if ")) and s.endswith(":"):
            kw, cond = s.split(" ", 1)
            out.append(f"{kw} ({cond[:-1]}) {{")
            stack.append(ind)
            continue
        if s == "else:":
            out[-1] = "} else {" if out[-1] == "}" else out[-1]
            stack.append(ind)
            continue
        m = re.match(r"(\w+), (\w+) = _qexp_parts\((.*)\)$", s)
        if m:
            names.update(m.group(1, 2))
            out.append(f"qexp_parts({m.group(3)}, &{m.group(1)}, &{m.group(2)});")
            continue
        m = re.match(r"([\w\[\]]+) (=|\+=|\*=|-=) (.*)$", s)
        if not m:
            raise ValueError(f"cannot translate: {s!r}")
        lhs = m.group(1)
        if re.fullmatch(r"\w+", lhs) and lhs not in ("k", "upd"):
            names.add(lhs)
        out.append(f"{lhs} {m.group(2)} {m.group(3)};")
    while stack:
        stack.pop()
        out.append("}")
    index = sorted(names & _INDEX)
    decl = "    double " + ", ".join(sorted(names - _INDEX)) + ";" + (
        "\n    long " + ", ".join(index) + ";" if index else "")
    return decl, "\n".join("    " + ln for ln in out)


def build(folder: Path, contract: bool = False) -> Path | None:
    """Compile the C reference into ``folder``; None when no C compiler is found.

    ``contract`` False (default): ``-ffp-contract=off``, the kernel's own IEEE arithmetic
    (numba does not fuse a * b + c): the program ends in the kernel's state to the last
    bit, so the two are timed on the same operations. True: the compiler's default under
    ``-march=native`` (gcc fuses into FMA instructions where the CPU has them): fewer
    instructions and different rounding, the speed a C programmer would get by default."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        return None
    from rins_cal import earth, navigate

    decl, body = _translate(inspect.getsource(navigate._nav_kernel))
    c = _HEAD % {"A": earth.A, "E2": earth.E2, "W": earth.RATE, "decl": decl, "body": body}
    src = folder / "strapdown_ref.c"
    src.write_text(c)
    exe = folder / ("strapdown_ref_fma" if contract else "strapdown_ref")
    flags = ["-O3", "-march=native"] + ([] if contract else ["-ffp-contract=off"])
    r = subprocess.run([cc, *flags, "-o", str(exe), str(src), "-lm"], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"the C reference did not compile:\n{r.stderr[-3000:]}")
    return exe
