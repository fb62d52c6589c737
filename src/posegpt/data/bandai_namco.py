"""``data=bandai_namco``: the Bandai-Namco-Research-Motiondataset, real mocap in BVH.

The public repository (github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset,
CC BY-NC 4.0) holds two datasets of the same 22-joint rig (``conf/data/rig/bandai_namco.yaml``),
each a folder ``dataset/Bandai-Namco-Research-Motiondataset-<n>/`` with ``data/*.bvh``, a
JSON file beside each (``{"content": i, "style": j}``) and ``cfg/content_label.txt`` /
``cfg/style_label.txt`` naming the indices (``dataset-<n>_walk`` ...):

- ``subset: 2`` (default): 2,902 clips of 10 contents in 7 styles;
- ``subset: 1``: 175 clips of 17 contents in 15 styles.

The contents are the actions; the style is kept as the clip's tag ``style``. Both label
files must list the contents and styles below, in this order (else the folder is not the
subset ``data.subset`` says). Mirroring swaps the labels of the sided contents (turn or
walk left/right, the left/right hand), :data:`MIRROR_PAIRS`, unless
``data.augment.mirror_labels`` gives a map of its own.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from posegpt.data.bvh_library import BvhDataModule
from posegpt.data.clips import Clip
from posegpt.data.preparation import Preparation, SourceProblem
from posegpt.errors import BadInputError, ConfigError

REPOSITORY = "https://github.com/BandaiNamcoResearchInc/Bandai-Namco-Research-Motiondataset"
CLONE_DIR = "data/Bandai-Namco-Research-Motiondataset"

CONTENTS = {
    1: (
        "walk",
        "run",
        "dash",
        "walk-back",
        "walk-left",
        "walk-right",
        "bow",
        "bye",
        "guide",
        "byebye",
        "respond",
        "call",
        "punch",
        "kick",
        "slash",
        "dance-long",
        "dance-short",
    ),
    2: (
        "walk",
        "walk-turn-left",
        "walk-turn-right",
        "run",
        "wave-both-hands",
        "wave-left-hand",
        "wave-right-hand",
        "raise-up-both-hands",
        "raise-up-left-hand",
        "raise-up-right-hand",
    ),
}
STYLES = {
    1: (
        "normal",
        "happy",
        "sad",
        "angry",
        "proud",
        "not-confident",
        "masculinity",
        "feminine",
        "childish",
        "old",
        "tired",
        "active",
        "musical",
        "giant",
        "chimpira",
    ),
    2: ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful"),
}
# The contents that become each other in a mirror image
MIRROR_PAIRS = {
    1: {"walk-left": "walk-right"},
    2: {
        "walk-turn-left": "walk-turn-right",
        "wave-left-hand": "wave-right-hand",
        "raise-up-left-hand": "raise-up-right-hand",
    },
}


def _check_subset(subset: Any) -> int:
    if subset not in CONTENTS or isinstance(subset, bool):
        raise ConfigError(
            "data.subset must be 1 (Dataset-1, 17 contents) or 2 (Dataset-2, 10 contents), "
            f"got {subset!r}"
        )
    return int(subset)


def styles_for(subset: int) -> list[str]:
    """The styles of Dataset-``subset`` (the ``${style_names:bandai_namco,<subset>}``
    resolver of ``conf/data/bandai_namco.yaml``)."""
    return list(STYLES[_check_subset(subset)])


def classes_for(subset: int) -> list[str]:
    """The contents of Dataset-``subset`` (the ``${class_names:bandai_namco,<subset>}``
    resolver of ``conf/data/bandai_namco.yaml``)."""
    return list(CONTENTS[_check_subset(subset)])


class BandaiNamcoDataModule(BvhDataModule):
    """``data=bandai_namco``.

    Args:
        subset: 2 (Dataset-2) or 1 (Dataset-1).
        root: that dataset's folder (holding ``data/`` and ``cfg/``).
        cache_dir: where the prepared clips go.
        rig: the rig's keys (``conf/data/rig/bandai_namco.yaml``).
        class_names: the subset's contents (its default), or None.
        augment: as :class:`MotionDataModule`'s; ``mirror_labels`` None means
            :data:`MIRROR_PAIRS` of the subset.
        **kwargs: the :class:`BvhDataModule` arguments but the label source.
    """

    dataset_name = "bandai_namco"

    def __init__(
        self,
        *,
        root: str,
        cache_dir: str,
        rig: dict[str, Any],
        subset: int = 2,
        class_names: Sequence[str] | None = None,
        style_names: Sequence[str] | None = None,
        augment: dict | None = None,
        **kwargs: Any,
    ) -> None:
        subset = _check_subset(subset)
        styles = list(STYLES[subset])
        if style_names is not None and list(style_names) != styles:
            raise ConfigError(
                f"data.style_names must be Dataset-{subset}'s {len(styles)} styles "
                f"({', '.join(styles[:3])}, ...): leave it to its default, "
                "${style_names:bandai_namco,${data.subset}}"
            )
        names = list(CONTENTS[subset])
        if class_names is not None and list(class_names) != names:
            raise ConfigError(
                f"data.class_names must be Dataset-{subset}'s {len(names)} contents "
                f"({', '.join(names[:3])}, ...): leave it to its default, "
                "${class_names:bandai_namco,${data.subset}}"
            )
        augment = dict(augment or {})
        if augment.get("mirror_labels") is None:
            augment["mirror_labels"] = MIRROR_PAIRS[subset]
        super().__init__(
            root=root,
            cache_dir=cache_dir,
            rig=rig,
            class_names=names,
            label_from="sidecar",
            label_key="content",
            augment=augment,
            style_names=styles,
            **kwargs,
        )
        self.subset = subset
        self.style_labels: list[str] = []

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "subset": self.subset}

    def require_root(self, what: str) -> None:
        """A missing dataset folder says how to get it."""
        if self.root.is_dir():
            return
        folder = f"Bandai-Namco-Research-Motiondataset-{self.subset}"
        if self.root.name == folder and self.root.parent.name == "dataset":
            clone = f"git clone {REPOSITORY} {self.root.parents[1]}"
        else:
            clone = f"git clone {REPOSITORY} {CLONE_DIR} and set data.root to its dataset/{folder}"
        raise BadInputError(f"data.root={self.root}: no such folder; get the data with: {clone}")

    def build(self, prep: Preparation) -> dict[str, list[Clip]]:
        self.require_root(f"Bandai-Namco-Research-Motiondataset-{self.subset}'s data/ and cfg/")
        self.label_file(prep, "content_label.txt", CONTENTS[self.subset], "contents")
        self.style_labels = self.label_file(prep, "style_label.txt", STYLES[self.subset], "styles")
        return super().build(prep)

    def label_file(
        self, prep: Preparation, name: str, expected: Sequence[str], what: str
    ) -> list[str]:
        """The names a ``cfg/`` label file lists (without the ``dataset-<n>_`` prefix),
        which must be the subset's own."""
        path = self.root / "cfg" / name
        if not prep.record(path):
            raise BadInputError(
                f"{path}: no such file; data.root should be the "
                f"Bandai-Namco-Research-Motiondataset-{self.subset} folder (with cfg/ and data/)"
            )
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise BadInputError(f"{path}: unreadable ({err})") from None
        prefix = f"dataset-{self.subset}_"
        names = [line.strip().removeprefix(prefix) for line in lines if line.strip()]
        if names != list(expected):
            raise BadInputError(
                f"{path}: lists the {what} {names[:4]}{' ...' if len(names) > 4 else ''}, not "
                f"Dataset-{self.subset}'s ({', '.join(expected[:4])}, ...): is data.subset right?"
            )
        return names

    def sidecar_tags(self, record: dict[str, Any], where: str) -> dict[str, str]:
        """The clip's style, by name."""
        style = record.get("style")
        if isinstance(style, bool) or not isinstance(style, int):
            raise SourceProblem("unknown style", f"{where}: no style index (key 'style')")
        if not 0 <= style < len(self.style_labels):
            raise SourceProblem(
                "unknown style",
                f"{where}: unknown style {style} (0..{len(self.style_labels) - 1} of "
                f"{Path('cfg') / 'style_label.txt'})",
            )
        return {"style": self.style_labels[style]}
