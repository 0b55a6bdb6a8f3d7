#!/usr/bin/env python3
"""Draws the default simulated world, a small flat (12 m x 8 m at 0.05 m per cell), as a ROS
map_server PGM + YAML: living room, hall, bedroom, kitchen and bathroom, 1.2 m doorways
(wheelchair-accessible), some furniture. Run it to regenerate flat.pgm; the output is committed."""

RES = 0.05
W, H = 240, 160  # cells
FREE, WALL = 254, 0
img = [[FREE] * W for _ in range(H)]  # img[row][col], row 0 = top (largest y)


def box(x0, y0, x1, y1, v=WALL):
    """Fills the world rectangle [x0, x1] x [y0, y1] (metres, origin at the map corner)."""
    for j in range(int(round(y0 / RES)), int(round(y1 / RES))):
        for i in range(int(round(x0 / RES)), int(round(x1 / RES))):
            if 0 <= i < W and 0 <= j < H:
                img[H - 1 - j][i] = v


t = 0.10  # wall thickness
# Outer walls.
box(0, 0, 12, t); box(0, 8 - t, 12, 8); box(0, 0, t, 8); box(12 - t, 0, 12, 8)
# A 1.5 m hall (y = 3.2..4.7) separates the south rooms (living, kitchen) from the north ones.
box(0, 3.1, 12, 3.1 + t)          # south wall of the hall
box(0, 4.7, 12, 4.7 + t)          # north wall of the hall
box(7.0, 0, 7.0 + t, 3.1)         # living room | kitchen
box(6.0, 4.7, 6.0 + t, 8)         # bedroom | bathroom
box(9.0, 4.7, 9.0 + t, 8)         # bathroom | study
# Doorways (1.2 m) cut back to free space.
box(2.4, 3.0, 3.6, 3.3, FREE)     # living room -> hall
box(8.9, 3.0, 10.1, 3.3, FREE)    # kitchen -> hall
box(1.9, 4.6, 3.1, 4.9, FREE)     # hall -> bedroom
box(6.9, 4.6, 8.1, 4.9, FREE)     # hall -> bathroom
box(10.2, 4.6, 11.4, 4.9, FREE)   # hall -> study
# Furniture.
box(0.8, 0.8, 2.6, 1.6)           # sofa
box(4.5, 1.2, 5.5, 2.2)           # table
box(10.5, 0.2, 11.8, 2.0)         # kitchen counter
box(7.6, 2.0, 8.6, 2.6)           # kitchen island
box(0.4, 6.2, 2.4, 7.7)           # bed
box(4.6, 7.2, 5.8, 7.8)           # wardrobe
box(11.0, 6.8, 11.8, 7.8)         # desk

with open("flat.pgm", "wb") as f:
    f.write(b"P5\n# wheelchair default world: a small flat\n%d %d\n255\n" % (W, H))
    f.write(bytes(v for row in img for v in row))
with open("flat.yaml", "w") as f:
    f.write("image: flat.pgm\nresolution: 0.050000\norigin: [0.000000, 0.000000, 0.000000]\n"
            "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
