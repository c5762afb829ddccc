"""Town recipes: the registry, validation and the town-id -> style mapping."""

from __future__ import annotations

import json

import pytest

from simdata.town import recipe
from simdata.town.recipe import Recipe, get_style, load_recipe, style_for, styles, town_seed


def test_registry_has_five_distinct_styles_in_order():
    registry = styles()
    assert list(registry)[:5] == list(recipe.STYLE_ORDER)
    generators = {registry[name].network.generator for name in recipe.STYLE_ORDER}
    assert generators == {"grid", "spider", "random", "plain"}
    # the highway-env scenes come after the five SUMO styles, never in a default town list
    scenes = {name: r.network.layout.scenario for name, r in registry.items() if r.network.is_highway}
    assert scenes == {"motorway": "highway", "roundabout": "roundabout"}
    assert {style_for(n) for n in range(1, 11)} == set(recipe.STYLE_ORDER)


def test_highway_layouts_refuse_unknown_scenarios_and_bad_numbers():
    with pytest.raises(
        ValueError, match="unknown highway-env scenario 'autobahn'.*highway, highway-fast, merge"
    ):
        recipe.HighwayLayout(scenario="autobahn")
    with pytest.raises(ValueError, match="lanes_count must be >= 0"):
        recipe.HighwayLayout(lanes_count=-1)
    assert recipe.HighwayLayout(lanes_count=3).config() == {"lanes_count": 3}


@pytest.mark.parametrize("name", [*recipe.STYLE_ORDER, "motorway", "roundabout"])
def test_every_style_round_trips_through_json(name):
    r = get_style(name)
    again = Recipe.from_dict(json.loads(json.dumps(r.to_dict())))
    assert again == r


def test_roadside_numbers_differ_like_towns_do():
    heights = {name: get_style(name).roadside.building_height_m for name in recipe.STYLE_ORDER}
    assert heights["downtown"][1] > 3 * heights["suburb"][1]
    assert get_style("suburb").roadside.hedge_fraction > get_style("downtown").roadside.hedge_fraction
    assert get_style("oldtown").roadside.setback_m < get_style("suburb").roadside.setback_m


def test_town_numbers_cycle_through_styles():
    assert [style_for(n) for n in range(1, 6)] == list(recipe.STYLE_ORDER)
    assert style_for(6) == style_for(1) and style_for(12) == style_for(2)
    assert town_seed(0, 6) != town_seed(0, 1)


def test_unknown_style_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown town style 'moon'.*downtown"):
        get_style("moon")


def test_unknown_key_is_rejected_with_the_valid_keys():
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['lanez'\].*valid keys"):
        load_recipe('name = "x"\n[network]\nlanez = 2\n', "x.toml")


@pytest.mark.parametrize(
    "text, message",
    [
        ('name = "x"\n[network]\nlanes = 0\n', "lanes must be between 1 and 5, got 0"),
        ('name = "x"\n[network]\ngenerator = "hex"\n', "unknown network generator 'hex'"),
        ('name = "x"\n[network]\nspeed_kmh = "fast"\n', "must be a number, got 'fast'"),
        ('name = "x"\n[roadside]\nbuilding_height_m = [30, 10]\n', "building_height_m must be"),
        ('name = "x"\n[demand]\npassenger_per_hour = -5\n', "must be >= 0, got -5"),
        ('name = "x"\n[network]\ngenerator = "grid"\n[network.layout]\nx_number = 1\n', "at least 2x2"),
        ('name = "x"\n[network\n', "not valid TOML"),
    ],
)
def test_bad_recipe_values_name_the_value(text, message):
    with pytest.raises(ValueError, match=message):
        load_recipe(text, "x.toml")
