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


def plot_margins(report_or_certs, path, *, title: str | None = None) -> Path:
    """Plot every margin over time (one panel per condition) and save it to ``path``.

    Positive margins hold; the zero line is drawn, violations are shaded and the worst
    point is marked. matplotlib is imported here (the Agg canvas, no pyplot: the user's
    backend is not touched). The format follows the suffix of ``path`` (png, pdf, svg).

    Parameters
    ----------
    report_or_certs : CertificateReport, a certificate, or a list of certificates
    path : str or Path
    title : str, optional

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
        rep = report_or_certs
    elif _is_cert(report_or_certs):
        rep = CertificateReport.of(report_or_certs)
    elif isinstance(report_or_certs, (list, tuple)):
        rep = CertificateReport.of(*report_or_certs)
    else:
        raise ValidationError("report_or_certs", "a CertificateReport or certificates", report_or_certs)
    series = [(n, np.asarray(t, float), np.asarray(v, float)) for n, t, v in rep.series()
              if np.asarray(t).size > 1]
    path = Path(path)
    if str(path) == "" or path.is_dir():
        raise ValidationError("path", "a file path (e.g. margins.png)", str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    k = max(1, len(series))
    fig = Figure(figsize=(8.0, 2.2 * k + 0.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axes = fig.subplots(k, 1, sharex=True, squeeze=False)[:, 0]
    if not series:
        axes[0].text(0.5, 0.5, "no time-dependent margins", ha="center", va="center",
                     transform=axes[0].transAxes)
    for ax, (name, t, v) in zip(axes, series):
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        ax.plot(t, v, lw=1.0, color="C0")
        ax.axhline(0.0, color="k", lw=0.8)
        neg = np.where(np.isfinite(v), v, np.inf) <= 0
        if np.any(neg):
            ax.fill_between(t, np.minimum(np.nan_to_num(v, nan=0.0), 0.0), 0.0, where=neg,
                            color="C3", alpha=0.3, lw=0, label="violated")
        fin = np.isfinite(v)
        if np.any(fin):
            i = int(np.argmin(np.where(fin, v, np.inf)))
            ax.plot([t[i]], [v[i]], "o", color="C3" if v[i] <= 0 else "C2", ms=4,
                    label=f"worst {v[i]:.4g} at {t[i]:.4g} s")
            ax.legend(loc="best", fontsize=7)
        ax.set_ylabel("margin", fontsize=8)
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    if title:
        fig.suptitle(title)
    fig.savefig(path, dpi=120)
    return path
