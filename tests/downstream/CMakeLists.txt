# A minimal downstream project: what a user of an installed libgrind writes.  Configured
# by tests/downstream/run.sh against a scratch install of the main build; links the
# shared library (grind::grind) or, with -DGRIND_DOWNSTREAM_STATIC=ON, the static one.
cmake_minimum_required(VERSION 3.18)
project(grind_downstream LANGUAGES C)

set(CMAKE_C_STANDARD 11)
set(CMAKE_C_STANDARD_REQUIRED ON)
option(GRIND_DOWNSTREAM_STATIC "Link grind::grind_static instead of grind::grind" OFF)

find_package(grind 0.1 REQUIRED)

add_executable(grind_downstream main.c)
if(GRIND_DOWNSTREAM_STATIC)
  target_link_libraries(grind_downstream PRIVATE grind::grind_static)
else()
  target_link_libraries(grind_downstream PRIVATE grind::grind)
endif()
