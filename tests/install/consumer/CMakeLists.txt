# A project that uses an installed sharpct the way a user's would (tests/install/install_test.cmake).
cmake_minimum_required(VERSION 3.25)
project(sharpct_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(sharpct CONFIG REQUIRED)
add_executable(consumer consumer.cpp)
target_link_libraries(consumer PRIVATE sharpct::sharpct)
