"""Each shipped model's card names the command that makes it, as someone in a fresh clone would type it: the CLI
parses it, it writes the model file the card sits beside, and the data it reads is where the clone has it."""
import json
import shlex
from pathlib import Path

import pytest

from reader.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
CARDS = sorted((ROOT / "models").glob("*.json"))


def test_every_model_has_a_card():
    assert {c.stem for c in CARDS} == {p.stem for p in (ROOT / "models").glob("*.safetensors")} != set()


@pytest.mark.parametrize("card_path", CARDS, ids=lambda p: p.name)
def test_the_cards_command_writes_this_model_from_data_a_clone_has(card_path):
    card = json.loads(card_path.read_text())
    commands = [card["command"], *card.get("reproduce", [])]
    parsed = []
    for command in commands:
        argv = shlex.split(command)
        assert argv[0] == "dronelight"
        args = build_parser().parse_args(argv[1:])  # exits (fails the test) on an option the CLI lacks
        assert Path(args.out) == Path("models") / f"{card_path.stem}.safetensors", command
        for folder in getattr(args, "data", None) or []:
            assert not Path(folder).is_absolute(), f"{folder}: a path of one machine, not the clone's"
            assert (ROOT / folder).is_dir(), folder
        parsed.append(args)
    if "folders" in card.get("data", {}):  # the card's data is its command's data
        assert card["data"]["folders"] == [str(f) for f in parsed[0].data]
