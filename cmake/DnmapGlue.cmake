# Build time: the programs' command lines, the tests and the benchmark drivers are glue around the
# libraries (CLI11 alone costs 5-8 s of code generation in every file that includes it). They build at -O1
# in Release and RelWithDebInfo (the sanitizer trees, where instrumentation doubles the cost of every
# optimisation pass); the libraries, where the time of a run goes (dnmap_core, dnmap_sim, dnmap_wire,
# dnmap_server, dnmap_client, dnmap_viewer), keep the build type's flags. Link it PRIVATE.
add_library(dnmap_glue INTERFACE)
target_compile_options(dnmap_glue INTERFACE $<$<AND:$<CONFIG:Release,RelWithDebInfo>,$<COMPILE_LANGUAGE:CXX>>:-O1>)
