# Warnings for the project's own targets only (generated and third-party code stay quiet).
add_library(dnmap_warnings INTERFACE)
target_compile_options(dnmap_warnings INTERFACE
  $<$<COMPILE_LANGUAGE:CXX>:-Wall -Wextra -Wpedantic -Wshadow=local -Wnon-virtual-dtor>
  $<$<COMPILE_LANGUAGE:C>:-Wall -Wextra>)
