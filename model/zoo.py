"""The model zoo: named checkpoints installed with the package, each beside its card.

``zoo/NAME.pt`` is a checkpoint and ``zoo/NAME.json`` its card: the task, protocol, split and input set,
what the model reads online, its own test figures beside its study's mean [min, max] over seeds, the code
commit that trained it and the file's sha256. :func:`resolve` turns what a command is given as its
CHECKPOINT (a file, or a zoo name) into a file, refusing a zoo file whose bytes are not its card's.
Nothing here imports torch, so listing the zoo stays fast.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.resume import sha256_file
from pipeline.userinput import InputError, read_card

# the zoo folder sits beside this package, in a checkout and in site-packages alike
ZOO = Path(__file__).resolve().parents[1] / "zoo"
CARD_KEYS = ("name", "file", "sha256", "task", "protocol", "split", "inputs", "reads_online", "metrics", "headline",
             "study", "code")


class ZooError(ValueError):
    """A CHECKPOINT that is neither a file nor a zoo name, a zoo file that differs from its card, or a card
    that cannot be read; the message says which and, for an unknown name, lists the zoo."""


@dataclass(frozen=True)
class ZooModel:
    """One zoo entry: ``name``, its ``card`` (the JSON as a dict) and ``path``, the checkpoint file."""

    name: str
    card: dict
    path: Path


def _card(path: Path) -> dict:
    try:
        card = read_card(path, required={k: str for k in ("name", "file", "sha256")})
    except InputError as e:
        raise ZooError(f"cannot read the zoo card: {e}") from None
    missing = [k for k in CARD_KEYS if k not in card]
    if missing:
        raise ZooError(f"{path}: zoo card lacks {missing}")
    if card["name"] != path.stem:
        raise ZooError(f"{path}: the card names {card['name']!r}, expected its file's name {path.stem!r}")
    return card


def models(folder: Path | None = None) -> dict[str, ZooModel]:
    """Every card in ``folder`` (``NAME.json``; default :data:`ZOO`) with its checkpoint, by name; empty without
    the folder."""
    found = {}
    for path in sorted(Path(folder or ZOO).glob("*.json")):
        card = _card(path)
        found[card["name"]] = ZooModel(name=card["name"], card=card, path=path.with_name(card["file"]))
    return found


def verified(model: ZooModel) -> Path:
    """``model``'s checkpoint file, once its sha256 is the card's; a missing or changed file is a
    :class:`ZooError`."""
    if not model.path.is_file():
        raise ZooError(f"zoo model {model.name!r}: its file {model.path} is missing")
    got = sha256_file(model.path)
    if got != model.card["sha256"]:
        raise ZooError(f"zoo model {model.name!r}: {model.path} has sha256 {got}, its card says "
                       f"{model.card['sha256']}; the file was changed or replaced, so it is not the model the card "
                       "describes (reinstall ptinet, or in a checkout restore zoo/ from git)")
    return model.path


def resolve(value: str | Path, folder: Path | None = None) -> Path:
    """The checkpoint file meant by ``value``: an existing file as it is (checked against its card when it is a
    zoo file), else the zoo model of that name (checked). Neither is a :class:`ZooError` listing the zoo."""
    path = Path(value)
    if path.is_file():
        model = zoo_model_at(path, folder)
        return verified(model) if model else path
    if path.is_dir():
        raise ZooError(f"{value}: a folder, expected a checkpoint file or a zoo name (`ptinet models` lists them)")
    found = models(folder)
    if str(value) in found:
        return verified(found[str(value)])
    names = ", ".join(found) or "none installed"
    raise ZooError(f"{value}: no such checkpoint file, and not a zoo model (the zoo: {names}; `ptinet models` "
                   "lists them)")


def zoo_model_at(path: Path, folder: Path | None = None) -> ZooModel | None:
    """The zoo model whose checkpoint is the file ``path``, or None."""
    if Path(path).resolve().parent != Path(folder or ZOO).resolve():
        return None
    return next((m for m in models(folder).values() if m.path.resolve() == Path(path).resolve()), None)


def spread(metric: dict, seeds: int) -> str:
    """A card metric's study figure over ``seeds`` seeds as the reports give it: ``mean [min, max]``, or the
    one value of one seed."""
    d, s = metric["digits"], metric["study"]
    if seeds == 1:
        return f"{s['mean']:.{d}f}"
    return f"{s['mean']:.{d}f} [{s['min']:.{d}f}, {s['max']:.{d}f}]"


def headline(card: dict) -> str:
    """The card's headline metrics in one line: this file's test figure, then its study's spread."""
    by_name = {m["name"]: m for m in card["metrics"]}
    n = len(card["study"]["seeds"])
    parts = []
    for name in card["headline"]:
        m = by_name[name]
        unit = f" {m['unit']}" if m.get("unit") else ""
        parts.append(f"{name} {m['file']:.{m['digits']}f}{unit} ({n} seed{'s' * (n > 1)}: {spread(m, n)})")
    return "; ".join(parts)


def table(found: dict[str, ZooModel]) -> str:
    """The zoo as a plain-text table, one model a line (what ``ptinet models`` prints)."""
    head = ("name", "task", "protocol", "inputs", "MB", "JAAD test, default split: this file (its study's mean [min, max])")
    rows = [(m.name, m.card["task"], m.card["protocol"], m.card["inputs"], f"{m.card.get('bytes', 0) / 1e6:.1f}",
             headline(m.card)) for m in found.values()]
    widths = [max(len(r[i]) for r in (head, *rows)) for i in range(len(head) - 1)]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(r, widths)) + "  " + r[-1] for r in (head, *rows))
