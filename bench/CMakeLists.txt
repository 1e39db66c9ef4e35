find_package(benchmark REQUIRED)

add_executable(backproject_bench backproject_bench.cc)
target_link_libraries(backproject_bench PRIVATE gsvloc_core benchmark::benchmark)

add_executable(render_bench render_bench.cc)
target_link_libraries(render_bench PRIVATE gsvloc_core benchmark::benchmark)
