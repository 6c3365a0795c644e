"""Small campaign files for the tests: the demo campaign with the cheapest settings."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def tiny_campaign(folder: Path, *, coarse: float = 4.0, replicates: int = 1, max_iterations: int = 2,
                  executor: str = "serial", extra: str = "") -> Path:
    """Write a campaign whose bulk-density stage is 2 densities x ``replicates`` pellet runs."""
    kpis = ROOT / "assets" / "paper" / "kpis.toml"
    materials = ROOT / "assets" / "paper" / "materials.toml"
    text = f"""
[campaign]
name = "tiny"
coarse = {coarse}

[materials]
file = "{materials}"
pellet = {{ density = 3985.0, sliding = 0.5, rolling = 0.3 }}
sinter = {{ density = 3500.0, sliding = 0.5, rolling = 0.1 }}

[experiments]
kpis = "{kpis}"

[stages.bulk_density]
materials = ["pellet"]
bracket = [3000.0, 5000.0]
replicates = {replicates}
max_iterations = {max_iterations}

[stages.single]
replicates = 2
pellet = {{ sliding = [0.3, 0.9], rolling = [0.2, 0.5] }}
sinter = {{ sliding = [0.2, 0.7], rolling = [0.0, 0.25] }}

[stages.screen]
replicates = 2

[stages.mixture]
replicates = 2
sliding = [0.7, 0.9]
rolling = [0.1, 0.25]

[execution]
executor = "{executor}"
{extra}
"""
    path = folder / "tiny.toml"
    path.write_text(text)
    return path
