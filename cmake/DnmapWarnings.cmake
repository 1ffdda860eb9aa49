# Warnings for the project's own targets only (generated and third-party code stay quiet).
add_library(dnmap_warnings INTERFACE)
target_compile_options(dnmap_warnings INTERFACE
  $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wpedantic -Wnon-virtual-dtor>
  # clang spells it differently; only GCC gets it.
  $<$<AND:$<COMPILE_LANGUAGE:CXX>,$<CXX_COMPILER_ID:GNU>>:-Wshadow=local>
  $<$<COMPILE_LANGUAGE:C>:-Wall -Wextra>)
