"""town.json, typed: what a built town folder is (its id, style, seed, recipe, files, size)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simdata.town.recipe import Recipe

TOWN_JSON = "town.json"
SUMO, HIGHWAY_ENV = "sumo", "highway-env"  # the two kinds of town


@dataclass(frozen=True)
class TownInfo:
    """A town folder's town.json. `highway_env` is set for a highway-env scene (its env id and
    config), and then `kind` is "highway-env"; a SUMO town has no such entry."""

    id: str
    style: str
    seed: int
    recipe: Recipe
    generator: str
    # file role -> name in the folder (a SUMO town: net, sumocfg, vtypes and a list of routes)
    files: dict[str, Any] = field(default_factory=dict)
    # the size of the town, in the numbers of simdata.town.network.Network.stats
    stats: dict[str, Any] = field(default_factory=dict)
    # an imported network's file name and sha256
    source: dict[str, str] | None = None
    highway_env: dict[str, Any] | None = None

    @property
    def kind(self) -> str:
        return HIGHWAY_ENV if self.highway_env is not None else SUMO

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TownInfo:
        try:
            return cls(
                id=str(data["id"]),
                style=str(data["style"]),
                seed=int(data["seed"]),
                recipe=Recipe.from_dict(data["recipe"]),
                generator=str(data["generator"]),
                files=dict(data.get("files", {})),
                stats=dict(data.get("stats", {})),
                source=data.get("source"),
                highway_env=data.get("highway_env"),
            )
        except KeyError as err:
            raise ValueError(
                f"{TOWN_JSON} lacks {err.args[0]!r}; rebuild the town with `simdata towns`"
            ) from err

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "style": self.style,
            "seed": self.seed,
            "recipe": self.recipe.to_dict(),
            "generator": self.generator,
            "files": self.files,
            "stats": self.stats,
        }
        if self.source is not None:
            out["source"] = self.source
        if self.highway_env is not None:
            out["highway_env"] = self.highway_env
        return out

    def write(self, folder: Path) -> None:
        text = json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n"
        (Path(folder) / TOWN_JSON).write_text(text, encoding="utf-8")


def read_town(folder: str | Path) -> TownInfo:
    """A built town's town.json; raises, naming the fix, if the folder holds no town."""
    path = Path(folder) / TOWN_JSON
    if not path.is_file():
        raise FileNotFoundError(
            f"{folder} is not a built town (no {TOWN_JSON}); build it with `simdata towns --out DIR`"
        )
    return TownInfo.from_dict(json.loads(path.read_text(encoding="utf-8")))
