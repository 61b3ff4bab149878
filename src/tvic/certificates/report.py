"""Aggregation of certificates into one table (what ``tvic check`` prints) and the margin plot."""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MissingDependencyError, ValidationError
from ._base import Row, jsonable

__all__ = ["CertificateReport", "plot_margins"]


def _is_cert(c) -> bool:
    return hasattr(c, "rows") and hasattr(c, "to_dict") and hasattr(c, "passed")


@dataclass(frozen=True, eq=False)
class CertificateReport:
    """Several certificates (schedule, MRAC, monitor) as one table.

    Attributes
    ----------
    certificates : tuple of (label, certificate)
        Any objects with ``rows``, ``passed``, ``to_dict()`` (and ``series()`` for plots):
        :class:`ScheduleCertificate`, :class:`MracCertificate`, :class:`MonitorReport`.
    """

    certificates: tuple

    @classmethod
    def of(cls, *certs, labels=None) -> "CertificateReport":
        """Build from certificates (``labels``: a name per certificate, default its kind)."""
        if len(certs) == 1 and isinstance(certs[0], (list, tuple)):
            certs = tuple(certs[0])
        if labels is None:
            labels = [c.to_dict().get("kind", f"certificate {i + 1}") if _is_cert(c) else ""
                      for i, c in enumerate(certs)]
        if len(labels) != len(certs):
            raise ValidationError("labels", f"{len(certs)} labels", len(labels))
        for i, c in enumerate(certs):
            if not _is_cert(c):
                raise ValidationError(f"certs[{i}]", "a certificate (rows, passed, to_dict)", c)
        return cls(tuple(zip([str(x) for x in labels], certs)))

    @property
    def rows(self) -> list[Row]:
        """Every condition: ``Row(name, passed, margin, worst_time, status, certified, note)``,
        names prefixed with the certificate's label."""
        out = []
        for label, c in self.certificates:
            for r in c.rows:
                out.append(r._replace(name=f"{label}: {r.name}" if label else r.name))
        return out

    @property
    def passed(self) -> bool:
        """True only when every deciding row (``gate``) of every certificate holds;
        informational rows (``gate=False``) are shown but do not decide."""
        return all(r.passed for r in self.rows if r.gate)

    def to_dict(self) -> dict:
        return jsonable({"passed": self.passed,
                         "rows": [r._asdict() for r in self.rows],
                         "certificates": [{"label": lb, **c.to_dict()} for lb, c in self.certificates]})

    def to_json(self, **kw) -> str:
        """Strict JSON (non-finite numbers as strings)."""
        return json.dumps(self.to_dict(), allow_nan=False, **kw)

    def series(self):
        out = []
        for label, c in self.certificates:
            if hasattr(c, "series"):
                for name, t, v in c.series():
                    out.append((f"{label}: {name}" if label else name, t, v))
        return out

    def format_table(self) -> str:
        """Plain-text table (the CLI may print it or build its own from ``rows``)."""
        head = ("condition", "result", "margin", "worst t [s]", "certified")
        lines = [(r.name, r.status.upper(), f"{r.margin:.6g}",
                  "" if not np.isfinite(r.worst_time) else f"{r.worst_time:.6g}",
                  "yes" if r.certified else "sampled") for r in self.rows]
        w = [max(len(h), *(len(l[i]) for l in lines)) if lines else len(h) for i, h in enumerate(head)]
        fmt = "  ".join(f"{{:<{x}}}" for x in w)
        out = [fmt.format(*head), fmt.format(*("-" * x for x in w))]
        out += [fmt.format(*l) for l in lines]
        out.append(f"overall: {'PASS' if self.passed else 'FAIL'}")
        return "\n".join(out)


def _panels(label, cert):
    """(title, units, t, values) per time-dependent condition of a certificate."""
    out = []
    conds = getattr(cert, "conditions", None)
    if conds is not None:
        for c in conds:
            t = np.asarray(c.t, float)
            if t.size > 1:
                title = f"{label}: {c.name}" if label else c.name
                if not c.gate:
                    title += "  [shown, not deciding]"
                out.append((title, c.units, t, np.asarray(c.values, float)))
        return out
    if hasattr(cert, "series"):
        for name, t, v in cert.series():
            if np.asarray(t).size > 1:
                out.append((f"{label}: {name}" if label else name, "", np.asarray(t, float),
                            np.asarray(v, float)))
    return out


def plot_margins(report_or_certs, path, *, title: str | None = None, labels=None) -> Path:
    """Plot every margin over time, **one panel per condition** (each in its own units), and
    save it to ``path``.

    Positive margins hold; the zero line is drawn, violations are shaded and the worst
    point is marked; the legend sits to the right of each panel (never over a curve).
    Conditions whose margin mixes units (the exact rate matrix of a configuration-dependent
    loop, rows of e and e') are listed in a footnote instead of drawn. Sampled per-time
    minima of box checks are drawn too. matplotlib is imported here (the Agg canvas, no
    pyplot: the user's backend is not touched). The format follows the suffix of ``path``.

    Parameters
    ----------
    report_or_certs : CertificateReport, a certificate, or a list of certificates
    path : str or Path
    title : str, optional
    labels : list of str, optional
        A label per certificate (with a list).

    Returns
    -------
    Path
    """
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is a dependency
        raise MissingDependencyError("plot_margins needs matplotlib (pip install matplotlib)") from exc
    if isinstance(report_or_certs, CertificateReport):
        items = list(report_or_certs.certificates)
    elif _is_cert(report_or_certs):
        items = [("", report_or_certs)]
    elif isinstance(report_or_certs, (list, tuple)):
        for i, c in enumerate(report_or_certs):
            if not _is_cert(c):
                raise ValidationError(f"report_or_certs[{i}]", "a certificate", c)
        lbs = [""] * len(report_or_certs) if labels is None else [str(x) for x in labels]
        if len(lbs) != len(report_or_certs):
            raise ValidationError("labels", f"{len(report_or_certs)} labels", len(lbs))
        items = list(zip(lbs, report_or_certs))
    else:
        raise ValidationError("report_or_certs", "a CertificateReport or certificates", report_or_certs)
    panels, mixed = [], []
    for label, c in items:
        for p in _panels(label, c):
            (mixed if p[1] == "mixed" else panels).append(p)
    path = Path(path)
    if str(path) == "" or path.is_dir():
        raise ValidationError("path", "a file path (e.g. margins.png)", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    k = max(1, len(panels))
    fig = Figure(figsize=(10.0, 1.9 * k + 0.9), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    if not panels:
        axes[0].text(0.5, 0.5, "no time-dependent margins", ha="center", va="center",
                     transform=axes[0].transAxes)
    for ax, (name, units, t, v) in zip(axes, panels):
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        fin = np.isfinite(v)
        ax.plot(t[fin], v[fin], lw=1.0, color="C0", label="margin")
        ax.axhline(0.0, color="k", lw=0.8)
        neg = fin & (v <= 0)
        if np.any(neg):
            ax.fill_between(t, np.where(neg, v, 0.0), 0.0, where=neg, color="C3", alpha=0.35,
                            lw=0, label=f"violated ({100 * np.mean(neg):.1f}% of samples)")
        if np.any(fin):
            i = int(np.argmin(np.where(fin, v, np.inf)))
            ax.plot([t[i]], [v[i]], "o", color="C3" if v[i] <= 0 else "C2", ms=4,
                    label=f"worst {v[i]:.4g} at {t[i]:.4g} s")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
        ax.set_ylabel(f"[{units}]" if units else "margin", fontsize=8)
        ax.set_title(name, fontsize=8, loc="left")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    sup = title or ""
    if mixed:
        sup += ("\n" if sup else "") + "not drawn (mixed units, sign only): " + "; ".join(m[0] for m in mixed)
    if sup:
        fig.suptitle(sup, fontsize=9)
    fig.savefig(path, dpi=110)
    return path
