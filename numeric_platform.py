"""The numeric platform: the same seed gives the same numbers on every x86-64 machine of the last decade.

A run's numbers go through code that picks its instructions by CPU: OpenBLAS chooses its kernels at load
time (numpy and scipy each ship a copy: numpy's matrix products and einsum, scipy's Cholesky, triangular
solves and the L-BFGS-B acquisition maximiser's vector operations), and numpy dispatches its SIMD loops
(exp, sin, sqrt, reductions) to the widest instruction set it finds. Kernels of different widths sum in
other orders, so the last bit of a GP posterior differs, Bayesian optimisation asks for another point,
and the whole run diverges. This module pins both to the x86-64-v3 level (AVX2 + FMA: Intel Haswell 2013
and later, AMD Zen 2017 and later) BEFORE numpy is loaded:

    import numeric_platform  # first of the package in every entry point: reproduce.py, analysis.py, ...
    numeric_platform.versions()   # packages and platform, recorded in every results file

Start reading at `pin`, which runs on import: it sets OPENBLAS_CORETYPE=Haswell (both copies read it when
they load) and NPY_ENABLE_CPU_FEATURES=X86_V3 (numpy's dispatch stops at AVX2, also on AVX-512 machines).
Pool workers inherit the environment; a Dask worker has loaded numpy before any of this package runs, so
`check_same` refuses, in one line, one that computes on another platform. A CPU below that level, one
that is not x86-64, or NUMERIC_PLATFORM=native in the environment runs its own kernels: `warning()` says
so in one line, and `describe()` records it, so that a resume on another platform is refused.
Measured (README: Same seed, same numbers): numpy's dispatch and scipy's OpenBLAS kernel changed the
numbers; numpy's OpenBLAS kernel, thread counts and AVX-512 in glibc did not; glibc's libm without FMA
(below the pinned level) changed MuJoCo's.
"""
import ctypes
import os
import platform
import re
import sys

PINNED_LEVEL = "x86-64-v3"  # AVX2, FMA, BMI1/2, F16C, LZCNT, MOVBE: every x86-64 CPU since 2013-2017
LEVEL_FLAGS = ("avx", "avx2", "fma", "bmi1", "bmi2", "f16c", "abm", "movbe")  # /proc/cpuinfo names; abm = LZCNT
PINNED_ENVIRONMENT = {
    "OPENBLAS_CORETYPE": "Haswell",     # OpenBLAS's AVX2 + FMA kernels (its Zen kernels are these too)
    "NPY_ENABLE_CPU_FEATURES": "X86_V3",  # numpy >= 2.4's dispatch target for x86-64-v3: nothing wider
}
OVERRIDDEN = ("NPY_DISABLE_CPU_FEATURES",)  # numpy refuses it beside NPY_ENABLE_CPU_FEATURES
# One BLAS thread per process: parallelism is across robots (--workers), and the GP's matrices are small
# (OpenBLAS's per-core default made the GP up to 10x slower with the other core busy).
BLAS_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
SWITCH = "NUMERIC_PLATFORM"  # NUMERIC_PLATFORM=native: run this CPU's own kernels (faster, not comparable)
PINNED_SIMD = "X86_V3"  # numpy's name of the widest dispatch target a pinned process may use


def cpu_flags(cpuinfo: str = "/proc/cpuinfo") -> set[str] | None:
    """The CPU's feature flags (Linux), or None where they cannot be read."""
    try:
        with open(cpuinfo) as file:
            for line in file:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return None


def pinnable(machine: str, flags: set[str] | None) -> str | None:
    """Why this machine cannot be pinned to PINNED_LEVEL (None: it can)."""
    if machine.lower() not in ("x86_64", "amd64"):
        return f"a {machine} CPU runs its own kernels"
    if flags is None:
        return "this system does not say which instructions its CPU has"
    missing = [flag for flag in LEVEL_FLAGS if flag not in flags]
    if missing:
        return f"this CPU lacks {', '.join(missing)} ({PINNED_LEVEL})"
    return None


def pin(environ=os.environ, machine: str | None = None, flags: set[str] | None = None) -> str | None:
    """Set the pinned environment for numpy and OpenBLAS, unless numpy is loaded already (then `check_same`
    judges what it runs) or the machine cannot be pinned. The reason it is not pinned, or None."""
    for variable, value in BLAS_THREADS.items():
        environ.setdefault(variable, value)
    if environ.get(SWITCH, "").lower() == "native":
        return f"{SWITCH}=native"
    reason = pinnable(machine or platform.machine(), cpu_flags() if flags is None else flags)
    if reason is None:
        for name in OVERRIDDEN:
            environ.pop(name, None)
        environ.update(PINNED_ENVIRONMENT)
    return reason


NOT_PINNED = pin() if "numpy" not in sys.modules else "numpy was loaded before numeric_platform"


def pinned(described: dict[str, str]) -> bool:
    """Whether a process described by `describe()` computes on the pinned platform."""
    return (described.get("numpy_simd") == PINNED_SIMD
            and all(described.get(copy, "").endswith(" " + PINNED_ENVIRONMENT["OPENBLAS_CORETYPE"])
                    for copy in ("numpy_blas", "scipy_blas")))


AUTHORS_MUJOCO = "2.3.7"  # the MuJoCo of the authors' runs: their fork's episodes reproduce bit for bit under it


def simulator_notice() -> str | None:
    """One line for a user whose MuJoCo is not the authors' (None when it is): another MuJoCo moves every
    episode (README: Quickstart). Reads the installed version without loading MuJoCo."""
    from importlib.metadata import PackageNotFoundError, version
    try:
        installed = version("mujoco")
    except PackageNotFoundError:
        return None  # the command that needs it says so when it loads it
    if installed == AUTHORS_MUJOCO:
        return None
    return (f"simulator: MuJoCo {installed}, not the authors' {AUTHORS_MUJOCO}: episodes, and so these numbers, are "
            f"not the authors' simulator's; files record the version and are not mixed across it (README: Quickstart)")


def warning() -> str | None:
    """One line for a user whose numbers are not the pinned platform's (None when they are)."""
    described = describe()
    if pinned(described):
        return None
    why = NOT_PINNED or f"numpy dispatches to {described['numpy_simd']}, OpenBLAS runs {described['numpy_blas']}"
    return (f"numeric platform: not pinned to {PINNED_LEVEL} ({why}): these numbers are this machine's own, and "
            f"a run made here resumes only on the same numeric platform (README: Same seed, same numbers)")


def _openblas(library: str) -> str:
    """'OpenBLAS 0.3.31 Haswell' for one loaded OpenBLAS (numpy's or scipy's copy), found by its file name."""
    names = sorted(set(re.findall(rf"(/\S*{library}\S*\.so\S*)", _maps())))
    for name in names:
        lib = ctypes.CDLL(name)
        for prefix, suffix in (("scipy_", "64_"), ("scipy_", ""), ("", "64_"), ("", "")):
            corename = getattr(lib, f"{prefix}openblas_get_corename{suffix}", None)
            config = getattr(lib, f"{prefix}openblas_get_config{suffix}", None)
            if corename and config:
                corename.restype = config.restype = ctypes.c_char_p
                version = config().decode().split()[1]
                return f"OpenBLAS {version} {corename().decode()}"
    return "unknown"


def _maps() -> str:
    try:
        with open("/proc/self/maps") as file:
            return file.read()
    except OSError:
        return ""


def describe() -> dict[str, str]:
    """The numeric platform this process computes with: numpy's widest SIMD dispatch target in use, the
    kernel of each OpenBLAS copy, and the C library (its libm serves MuJoCo and numpy's scalar loops)."""
    import scipy.linalg  # noqa: F401  loads scipy's OpenBLAS
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    in_use = [target for target in __cpu_dispatch__ if __cpu_features__.get(target)]
    return {"cpu": platform.machine(), "numpy_simd": in_use[-1] if in_use else "baseline",
            "numpy_blas": _openblas("libscipy_openblas64_"), "scipy_blas": _openblas("libscipy_openblas-"),
            "libc": " ".join(platform.libc_ver()).strip() or "unknown"}


def versions() -> dict[str, str]:
    """What a run's numbers depend on besides its Config: the package versions and the numeric platform
    (recorded in every results file; --resume refuses a change unless --allow-version-change)."""
    import mujoco
    import numpy
    import scipy
    return {"python": platform.python_version(), "numpy": numpy.__version__, "scipy": scipy.__version__,
            "mujoco": mujoco.__version__, **describe()}


def check_same(where: str, theirs: dict[str, str]) -> None:
    """ValueError (one line) when a process elsewhere (a Dask worker) computes on another numeric platform."""
    ours = describe()
    differ = [f"{key} {theirs.get(key)} (here {value})" for key, value in ours.items() if theirs.get(key) != value]
    if differ:
        raise ValueError(f"{where} computes on another numeric platform: {', '.join(differ)}; start it with "
                         + " ".join(f"{k}={v}" for k, v in PINNED_ENVIRONMENT.items()) + " in its environment")
