"""Draw docs/images/houses.png: one episode in each of three generated houses.

    python docs/make_house_figure.py [--data-dir data]
"""

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from pirlnav.config import EpisodeConfig, SimConfig, TaskConfig  # noqa: E402
from pirlnav.sim.generate import load_or_generate  # noqa: E402
from pirlnav.sim.navmesh import build_navgrid  # noqa: E402
from pirlnav.task.episodes import house_episodes, split_seeds  # noqa: E402
from pirlnav.task.show import draw_episode  # noqa: E402


def view_interest(house, episode) -> float:
    """Spread of depth in the start view: large when the view shows a room, not a wall."""
    from pirlnav.sim.render import Renderer
    from pirlnav.sim.world import build_world_bank

    cam = episode.start_position + np.array([0.0, 0.88, 0.0])
    out = Renderer(build_world_bank([house]), 32, 32).render(
        np.zeros(1, np.int64), cam[None], np.array([episode.start_yaw]), np.zeros(1))
    return float(out["depth"].std())


def main() -> None:
    """Render three episode figures and stack them into one PNG."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data-dir", default="data")
    ap.add_argument("--out", default=str(Path(__file__).parent / "images" / "houses.png"))
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    rows = []
    for preset, index in (("S", 0), ("S", 3), ("M", 0)):
        seed = split_seeds("val", 1, index)[0]
        house = load_or_generate(Path(args.data_dir) / "houses", preset, seed)
        nav = build_navgrid(house)
        eps, goals = house_episodes(house, nav, SimConfig(), TaskConfig(),
                                    EpisodeConfig(episodes_per_house=12))  # fmt: skip
        ep = max(eps, key=lambda e: view_interest(house, e))  # not a start facing a wall
        fig = draw_episode(house, nav, ep, goals[ep.object_category], resolution=160)
        fig.canvas.draw()
        rows.append(np.asarray(fig.canvas.buffer_rgba())[..., :3])
        plt.close(fig)
    width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0)), constant_values=255) for r in rows]
    img = Image.fromarray(np.concatenate(rows, axis=0))
    img = img.resize((img.width * 2 // 3, img.height * 2 // 3), Image.LANCZOS)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    img.save(args.out, optimize=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
