from __future__ import annotations

from dataclasses import dataclass

HELP = "The inspector on the bundled CLEVR-Assembly sample scenes with the bundled model, refined by synthesis (offline)."


@dataclass
class Config:
    host: str = "127.0.0.1"
    """Address to bind; anything but 127.0.0.1 exposes the UI (it has no authentication)."""
    port: int = 8080
    """Port to serve on."""
    threads: int | None = None
    """Torch CPU threads (default 1, or $OMP_NUM_THREADS when set; docs/model.md, "Any machine")."""
    refine: bool = True
    """Refine each scene by synthesis (render-and-compare + physics) when first shown; toggle back in the UI."""


def run(cfg: Config) -> int:
    from app.cli import UserError
    from viewers.inspector import Inspector
    from viewers.loading import DEMO_DATA, InspectorInputError, model_predictor, open_path

    params = None
    if cfg.refine:
        from core_model.sim.synthesis.search import RefineParams

        params = RefineParams()
    predictor = model_predictor(refine=params)
    try:
        # cache=False: the bundled scenes stay untouched (a model run on 8 scenes takes about a second)
        entries = open_path(DEMO_DATA, predictor=predictor, refine=predictor.refine if cfg.refine else None,
                            progress=True, cache=False)
    except InspectorInputError as e:
        raise UserError(f"{e} (the bundled sample scenes are missing: reinstall the package)") from None
    Inspector(entries, host=cfg.host, port=cfg.port).serve_forever()
    return 0
