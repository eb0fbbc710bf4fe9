"""A progress bar on stderr, so stdout stays clean for --json."""
import sys
import time


def progress(items, label: str, enabled: bool = True, each: int = 1, total: int | None = None):
    """Yield the items, drawing the bar; each item stands for `each` of `total` units (a
    chunk of steps, say)."""
    items = list(items)
    n = len(items)
    total = n * each if total is None else total
    start = time.perf_counter()
    # Redraw at most a few hundred times: a co-simulation has tens of thousands of steps.
    every = max(1, n // 200)
    for i, item in enumerate(items):
        if enabled and i % every == 0:
            _draw(label, min(i * each, total), total, time.perf_counter() - start)
        yield item
    if enabled:
        _draw(label, total, total, time.perf_counter() - start)
        sys.stderr.write("\n")
        sys.stderr.flush()


def _draw(label: str, done: int, total: int, elapsed: float) -> None:
    width = 30
    filled = int(width * done / max(total, 1))
    eta = elapsed / done * (total - done) if done else 0.0
    sys.stderr.write(f"\r{label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total} {elapsed:5.1f} s, {eta:4.0f} s left")
    sys.stderr.flush()
