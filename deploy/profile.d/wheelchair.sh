# The wheelchair unit keeps its iceoryx2 files in its runtime directory (see
# wheelchair.service): `wheelchair status`, `goal` and `restart` find them through this variable.
# Members of the wheelchair group may read them (mode 0750).
export WHEELCHAIR_IPC_DIR=/run/wheelchair
# The rider's named places (`wheelchair goal kitchen`, `wheelchair places`): the same file the
# robot config's [console] places key names, so the console's buttons and the command line agree.
export WHEELCHAIR_PLACES=/etc/wheelchair/places.yaml
