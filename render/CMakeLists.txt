# render/: the OSMesa off-screen RGB-D renderer (issue 4). Nothing is built here yet;
# the closed loop runs with oracle sensing until it lands.
message(STATUS "softservo: render/ (OSMesa camera) not implemented yet - oracle sensing only")
