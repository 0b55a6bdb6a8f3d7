# small-house.pgm saved as PNG with a block-style YAML, the way other tools write maps:
# comments, a quoted image name, block lists and an unknown key.
image: "small-house.png"
mode: trinary
resolution: 0.05
origin:
  - -12.5
  - -12.5
  - 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
saved_by: "drawing program"
