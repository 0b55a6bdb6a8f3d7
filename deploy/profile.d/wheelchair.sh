# The wheelchair unit keeps its iceoryx2 files in its runtime directory (see
# wheelchair.service): `wheelchair status`, `goal` and `restart` find them through this variable.
# Members of the wheelchair group may read them (mode 0750).
export WHEELCHAIR_IPC_DIR=/run/wheelchair
