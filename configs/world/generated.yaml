# A building of the generated family (slam_ann/sim/building.py): a grid of room blocks with a
# corridor round each, doorways, pillars, clutter, maybe a featureless stretch, and a default route
# that drives every corridor. world.seed picks the building; world.size=[length,width] fixes the
# floor (null: drawn from building.length_range x width_range). The family's ranges are
# world.building.* (slam_ann.sim.config.BuildingConfig); our design, sizes of ordinary office floors.
name: generated
map: null
resolution: 0.05
margin: 0.5
seed: 0
size: null
