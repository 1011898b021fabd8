"""What the benchmarks record about the machine they ran on (imported by the bench scripts,
which run from this folder)."""

import platform


def cpu_steal() -> tuple[int, int]:
    """(stolen, all) CPU time so far, in jiffies of all CPUs: the time the hypervisor gave this
    VM's CPUs to other guests, which slows everything measured here (Linux; (0, 0) elsewhere)."""
    try:
        times = [int(v) for v in open("/proc/stat").readline().split()[1:9]]
    except OSError:
        return 0, 0
    return times[7], sum(times)


def stolen_share(before: tuple[int, int]) -> float:
    """The share of all CPU time stolen since `before` (a `cpu_steal()` reading)."""
    stolen, total = (now - then for now, then in zip(cpu_steal(), before))
    return stolen / total if total else 0.0


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
