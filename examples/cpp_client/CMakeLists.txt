# Wire-format example for a C++ controller (not built by the project's CI).
cmake_minimum_required(VERSION 3.16)
project(phri_cpp_client CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(cppzmq REQUIRED)   # apt install libzmq3-dev cppzmq-dev (or vcpkg cppzmq)
add_executable(phri_client main.cpp)
target_link_libraries(phri_client cppzmq)
