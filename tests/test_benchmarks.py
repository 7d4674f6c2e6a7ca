"""results/jaad/benchmarks.py: the README holds the same tables as benchmarks.md, its prose left as it is."""
import pytest

from scriptkit import load_script

benchmarks = load_script("results/jaad/benchmarks.py")


def test_into_readme_replaces_the_heading_and_table_and_keeps_the_prose_around_them():
    readme = "\n".join(["# Top", "", "### PCPA crossing benchmark: JAAD test", "", "Samples: old.", "",
                        "| a |", "|---|", "| 1 |", "", "Our words about it.", "", "### next", "kept"])
    section = ["## PCPA crossing benchmark: JAAD test", "", "Samples: new.", "", "| a |", "|---|", "| 2 |", "| 3 |", ""]
    out = benchmarks.into_readme(readme, section).split("\n")
    assert out == ["# Top", "", "### PCPA crossing benchmark: JAAD test", "", "Samples: new.", "",
                   "| a |", "|---|", "| 2 |", "| 3 |", "", "Our words about it.", "", "### next", "kept"]


def test_into_readme_without_the_heading_says_so():
    with pytest.raises(SystemExit, match="no heading '### pie protocol'"):
        benchmarks.into_readme("# Top\n", ["## pie protocol", "", "| a |", ""])
