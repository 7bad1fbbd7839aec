"""PNG plots of a benchmark run (matplotlib, headless): error against time per strategy,
walkthrough Mrays/s per ray type and strategy, and primary-ray Mrays/s per packet size."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

COLORS = {"bsp": "tab:orange", "bvh": "tab:blue", "coupled": "tab:green", "cycles": "tab:red", "tandem": "tab:purple"}


def _footer(fig, machine):
    if machine:
        fig.text(
            0.01,
            0.01,
            f"{machine['cpu']} | {machine.get('compiler', '?')} | {machine.get('simd', '?')} | "
            f"threads {machine.get('threads', 1)} | commit {machine['commit']} | {machine['date']}",
            fontsize=6,
            color="grey",
        )


def _save(fig, path, machine):
    """Footer, layout and PNG of a finished figure."""
    _footer(fig, machine)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def error_vs_time_plot(records, path, machine=None):
    rows = [r for r in records if r["kind"] == "error_vs_time"]
    if not rows:
        return None
    scenes = sorted({r["scene"] for r in rows})
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.5 * len(scenes), 4.2), squeeze=False)
    for ax, scene in zip(axes[0], scenes, strict=True):
        for strategy in dict.fromkeys(r["strategy"] for r in rows if r["scene"] == scene):
            mine = [r for r in rows if r["scene"] == scene and r["strategy"] == strategy]
            seconds = [r["seconds"] for r in mine]
            color = COLORS.get(strategy)
            ax.loglog(seconds, [r["relative_rmse"] for r in mine], "o-", color=color, label=f"{strategy} measured")
            est = [(r["seconds"], r["estimated_error"]) for r in mine if r["estimated_error"]]
            if est:
                ax.loglog(*zip(*est, strict=True), "x--", color=color, alpha=0.7, label=f"{strategy} estimated")
        ax.set_title(f"{scene}: error against run time")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("relative RMS error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path, machine)


def walkthrough_plot(records, path, machine=None):
    rows = [r for r in records if r["kind"] == "walkthrough"]
    if not rows:
        return None
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    strategies = ("bsp", "bvh", "coupled")
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.0 * len(scenes), 4.0), squeeze=False)
    for ax, scene in zip(axes[0], scenes, strict=True):
        types = list(dict.fromkeys(r["ray_type"] for r in rows if r["scene"] == scene))
        width = 0.8 / len(strategies)
        for k, strategy in enumerate(strategies):
            values = [
                next(
                    (
                        r["mrays_per_s"]
                        for r in rows
                        if (r["scene"], r["ray_type"], r["strategy"]) == (scene, t, strategy)
                    ),
                    0,
                )
                for t in types
            ]
            ax.bar([i + k * width for i in range(len(types))], values, width, label=strategy, color=COLORS[strategy])
        ax.set_xticks([i + width for i in range(len(types))], types)
        ax.set_title(f"{scene} walkthrough")
        ax.set_ylabel("Mrays/s (one thread)")
        ax.legend(fontsize=7)
    return _save(fig, path, machine)


def packet_size_plot(records, path, machine=None):
    """The paper's Fig. 4: Mrays/s of primary rays per tree and packet size, the bar at the
    mean over the views and the whisker from the slowest to the fastest view; Embree's
    single rays as a dashed line."""
    from tools.packet_sizes import summarize

    rows = summarize(records)
    if not rows:
        return None
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    packets = list(dict.fromkeys(r["packet"] for r in rows if r["tree"] != "embree"))
    trees = ("bsp", "bvh")
    fig, axes = plt.subplots(1, len(scenes), figsize=(5.0 * len(scenes), 4.0), squeeze=False)
    for ax, scene in zip(axes[0], scenes, strict=True):
        width = 0.8 / len(trees)
        for k, tree in enumerate(trees):
            mine = {r["packet"]: r for r in rows if r["scene"] == scene and r["tree"] == tree}
            xs = [i + k * width for i, p in enumerate(packets) if p in mine]
            means = [mine[p]["mrays_per_s"] for p in packets if p in mine]
            low = [mine[p]["mrays_per_s"] - mine[p]["min"] for p in packets if p in mine]
            high = [mine[p]["max"] - mine[p]["mrays_per_s"] for p in packets if p in mine]
            ax.bar(xs, means, width, yerr=[low, high], capsize=3, label=tree, color=COLORS[tree])
        embree = next((r for r in rows if r["scene"] == scene and r["tree"] == "embree"), None)
        if embree:
            ax.axhline(embree["mrays_per_s"], color="black", linestyle="--", linewidth=1, label="embree single")
        ax.set_xticks([i + width / 2 for i in range(len(packets))], packets)
        ax.set_title(f"{scene}: primary rays by packet size")
        ax.set_ylabel("Mrays/s (one thread)")
        ax.legend(fontsize=7)
    return _save(fig, path, machine)
