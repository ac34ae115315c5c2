"""The ``ilcrf`` command line (one sub-command per job; ``ilcrf COMMAND --help``).

* ``ilcrf demo --out DIR``: the main job on the embedded default data (synthetic rooms
  and the AI2-THOR rooms of the procthor package): learn affordances, arrange a room
  with ILCRF and the Obj baseline (its objects taken out and put back), label a THOR
  room's point-cloud segments, run a short multi-chain diagnostic, and write the
  figures, a GLB export, ``summary.json`` and ``report.md`` to DIR.
* ``ilcrf fit``: fit a model variant (``models/*.toml``) on rooms; writes a model file.
* ``ilcrf arrange``: place objects in a scene with a fitted model file.
* ``ilcrf label``: train a CRF labeler on N rooms and label one held-out room's segments.
* ``ilcrf compare``: the model-swap table (cross-validated arrangement errors).
* ``ilcrf plot``: figures from a model file, a learned-affordances file or an
  experiment JSON.

Model files (``ilcrf fit --out model.pt``) hold the fitted pieces as plain tensors,
lists and dicts (``torch.save``; read back with ``weights_only=True``): the variant's
settings, the support model, the psi_oo Gaussians and the learned affordances.

User errors (a missing file, bad JSON, an unknown model or category, a bad argument)
print one line on stderr and exit with status 2; ``--debug`` shows the traceback.
"""

from ilcrf_pyro.cli.parser import build_parser, main

__all__ = ["build_parser", "main"]
