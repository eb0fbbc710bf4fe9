"""A packaged site with hanging ties, written as a user would: an [[override]] in the file."""
from importlib import resources
from pathlib import Path

from fmu_track.site import load_site


def hanging_tie_site(folder: Path, first: int, last: int | None = None, base: str = "kingston-site1"):
    """`base` with the ballast gone (7 kN/m left) under supports first .. last."""
    text = (resources.files("fmu_track.sites") / f"{base}.toml").read_text()
    last = first if last is None else last
    text = text.replace("[subgrade]", f'[[override]]\nfirst = {first}\nlast = {last}\nnote = "hanging tie"\n'
                        '[override.ballast]\nstiffness = 7e3\n\n[subgrade]', 1)
    path = Path(folder) / f"{base}-tie-{first}-{last}.toml"
    path.write_text(text)
    return load_site(str(path))
