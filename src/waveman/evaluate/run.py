"""One call for the whole cross-position evaluation: jobs -> results.json, report.md, figures."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from . import protocol
from .protocol import THREE, Context, job_list, run_jobs

#: ``--preset`` of the evaluation -> preset of :func:`waveman.train.classifier.fit`.
TRAIN_PRESET = {"quick": "quick", "full": "paper"}


def resolve_epochs(preset: str, epochs: int | None) -> int | None:
    """The epochs to pass to ``fit``: explicit, else the training preset's own (``fit`` would
    replace a preset's epochs by the 70-epoch default when given ``epochs=None``)."""
    from ..train.classifier import PRESETS

    if epochs is not None:
        return int(epochs)
    return PRESETS[TRAIN_PRESET[preset]]["train"].get("epochs")


def enhancer_config(preset: str, iterations: int | None):
    """The enhancer settings of evaluation ``preset`` with ``iterations`` overridden."""
    return protocol.enhancer_config(TRAIN_PRESET[preset], iterations)


def cross_position(data: str | Path, out: str | Path, seeds: Sequence[int] = (0,), preset: str = "full",
                   tables: Sequence[str] = ("cross_position", "ablation", "comparison"), executor: str = "local",
                   workers: int | None = None, ray_address: str | None = None, epochs: int | None = None,
                   figures: bool = True, docs: str | Path | None = None, command: str = "",
                   progress: bool = True, enhancer_iterations: int | None = None) -> dict:
    """Run (or resume) the protocol on ``data`` and write ``out``/results.json, report.md, *.png."""
    from ..io.dataset import open_dataset
    from . import report

    if preset not in TRAIN_PRESET:
        raise ValueError(f"preset {preset!r} is not one of {list(TRAIN_PRESET)}")
    if epochs is not None and epochs < 1:
        raise ValueError(f"epochs must be >= 1, got {epochs}")
    ds = open_dataset(data)  # missing / corrupt file: DatasetError (a ValueError) now, not after hours
    protocol.check_dataset(ds.meta)
    jobs = job_list(seeds, tables)
    if executor == "ray":
        protocol.connect_ray(ray_address)  # an address that does not answer fails here, before any job
    elif executor != "local":
        raise ValueError(f"executor {executor!r} is not one of local, ray")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    ctx = Context(dataset=str(Path(data).resolve()), out_dir=str(out.resolve()), preset=TRAIN_PRESET[preset],
                  epochs=resolve_epochs(preset, epochs), cache_dir=str((out / "features").resolve()),
                  enhancer_iterations=enhancer_iterations)
    results = run_jobs(jobs, ctx, executor=executor, workers=workers, ray_address=ray_address, progress=progress)
    res = report.build(results, {"path": str(data), "sha256": ds.sha256()}, preset, command)
    figs: list[str] = []
    if figures:
        figs = _figures(ds, res, results, out)
    report.write(out, res, figs)
    if docs:
        write_docs(docs, "cross_position", res, figs, out)
    return res


def _figures(ds, res: dict, results, out: Path) -> list[str]:
    from . import figures as F

    paths = []
    if res["tables"]["cross_position"]:
        paths.append(F.fig7(res, out / "fig7_seen_unseen.png"))
    for v in ("ours", "baseline"):
        rs = [r for r in results if tuple(r.job.train) == THREE and r.job.variant == v]
        if rs:
            paths.append(F.confusion(rs, f"{v}, trained at P1,P3,P5", out / f"confusion_{v}.png"))
    if res["tables"]["comparison"]:
        paths.append(F.random_bars(res, out / "fig9b_random_position.png"))
    paths.append(F.scatter_raw_vs_aligned(ds, out / "fig9a_scatter.png"))
    fig4_paths, metrics = F.fig4(ds, out)
    paths += fig4_paths
    res["fig4_metrics"] = metrics
    return [p.name for p in paths]


def write_docs(path: str | Path, section: str, res: dict, figs: Sequence[str], out: Path) -> Path:
    """Replace ``section`` of the docs page ``path`` with the report of ``res`` (figures are copied
    next to the page under ``results/<section>/``), leaving the other sections as they are."""
    import shutil

    from . import report

    page = Path(path)
    page.parent.mkdir(parents=True, exist_ok=True)
    fig_dir = page.parent / "results" / section
    rel = []
    if figs:
        fig_dir.mkdir(parents=True, exist_ok=True)
        for f in figs:
            shutil.copy2(out / f, fig_dir / f)
            rel.append(f"results/{section}/{f}")
    if section == "cross_position":
        title = "Cross-position evaluation (simulated data, Section V)"
        body = report.markdown(res, rel)
    else:
        from .crossdistance import markdown as cd_markdown

        adapt = {"none": "", "session": " (session adaptation)",
                 "self": " (session adaptation and self-training)",
                 "self-pooled": " (session adaptation and pooled self-training)",
                 "co-pooled": " (session adaptation and co-training with the raw pipeline)"}.get(res.get("adapt", "none"), "")
        title = "Cross-distance evaluation on real mHomeGes recordings" + adapt
        body = cd_markdown(res)
    start, end = f"<!-- section:{section} -->", f"<!-- /section:{section} -->"
    block = f"{start}\n## {title}\n\n{body}\n{end}\n"
    head = ("# Results\n\nGenerated by `waveman evaluate ... --docs docs/results.md`; never edit by hand: "
            "rerun the command written in each section.\n\n")
    text = page.read_text() if page.exists() else head
    if start in text and end in text:
        a, b = text.index(start), text.index(end) + len(end)
        text = text[:a] + block.rstrip("\n") + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + block
    tmp = page.with_name(f".{page.name}.tmp")
    tmp.write_text(text)
    tmp.replace(page)
    return page
