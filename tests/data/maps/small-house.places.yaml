# Named places of small-house.yaml (map frame, metres; optional heading in radians), for
# `wheelchair sim --world tests/data/maps/small-house.yaml --places tests/data/maps/small-house.places.yaml`
# and the rider's page. Each lies in free space at least 1 m from the nearest wall.
kitchen: [1.0, 3.5, 1.57]
dining room: [6.5, -2.0]
living room: [2.4, -4.0]
bedroom: [-5.2, -3.5]
study: [-7.7, 0.1]
