"""Files of rig runs: ``snapshots.h5`` (with the result under ``/rig``), ``screenshot.png``,
``result.json`` and, for one run, ``vtk/``.

A batch writes one snapshot file for all its worlds and one folder per world
(``world_NNN/screenshot.png``, ``world_NNN/result.json``); a single run
(``calibrate rig``) writes its world's files in the output folder itself.
"""

import json
import logging
from pathlib import Path

import h5py

from dem.snapshots import SnapshotWriter

log = logging.getLogger(__name__)


class BatchOutput:
    """Output folder of a batch; ``single=True`` puts world 0's files in the folder itself;
    ``writer`` (a :class:`dem.snapshots.SnapshotWriter`) replaces the new snapshot file."""

    def __init__(self, out_dir, batch, *, snapshots: bool = True, single: bool = False, writer=None):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.batch, self.single = batch, single
        self.h5 = self.dir / "snapshots.h5" if snapshots or writer is not None else None
        if writer is not None:  # a writer that continues an existing file (resume)
            self.writer = writer
        else:
            self.writer = SnapshotWriter(self.h5, batch.sim) if snapshots else None

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def world_dir(self, k: int) -> Path:
        return self.dir if self.single else self.dir / f"world_{k:03d}"

    def write_worlds(self, results) -> list:
        """``screenshot.png`` and ``result.json`` of every world; the results also under
        ``/rig`` of the snapshot file."""
        from imaging import write_image

        docs = []
        for k, res in enumerate(results):
            d = self.world_dir(k)
            d.mkdir(parents=True, exist_ok=True)
            doc = res.as_dict()
            files = dict(result=str(d / "result.json"), snapshots=None if self.h5 is None else str(self.h5))
            if res.image is not None:
                png = d / "screenshot.png"
                write_image(png, res.image)
                files["screenshot"] = str(png)
            doc["files"] = files
            (d / "result.json").write_text(json.dumps(doc, indent=1))
            docs.append(doc)
        if self.h5 is not None:
            write_rig_metadata(self.h5, docs)
        return docs


def write_rig_metadata(h5_path, results: list):
    """Store the worlds' results (JSON, with their cameras) as attributes of ``/rig`` in the
    HDF5 file, so that ``calibrate render`` / ``calibrate measure`` work on the file alone."""
    with h5py.File(h5_path, "a") as f:
        g = f.require_group("rig")
        g.attrs["results"] = json.dumps(results)


def read_rig_metadata(h5_path) -> list:
    """The worlds' results stored by :func:`write_rig_metadata`."""
    with h5py.File(h5_path, "r") as f:
        if "rig" not in f or "results" not in f["rig"].attrs:
            from .stages import PROGRESS_ATTR

            partial = any(PROGRESS_ATTR in g.attrs for g in f.get("snapshots", {}).values())
            if partial:
                raise ValueError(f"{h5_path} is a rig run that did not finish (its snapshots hold stage progress but "
                                 "there is no result): continue it with `calibrate rig SCENE --out DIR --resume`")
            raise ValueError(f"{h5_path} has no /rig results: not written by a rig run")
        return json.loads(f["rig"].attrs["results"])
