# dnmap_idl_library(<name> <file.idl>)
# Generates the IDL for each enabled DDS vendor into its own directory (fastddsgen and idlc both
# write <Stem>.h, so they must never share one) and wraps each in a static library:
#   <name>_fastdds   (links fastrtps, fastcdr)   include "<Stem>PubSubTypes.h"
#   <name>_cyclone   (links CycloneDDS::ddsc)    include "<Stem>.h"
# Only the transport backends may link these.
function(dnmap_idl_library name idl_file)
  get_filename_component(idl_abs ${idl_file} ABSOLUTE)
  get_filename_component(stem ${idl_file} NAME_WE)
  if(DNMAP_WITH_FASTDDS)
    set(out ${CMAKE_CURRENT_BINARY_DIR}/${name}_fastdds)
    set(gen ${out}/${stem}.cxx ${out}/${stem}PubSubTypes.cxx)
    # No -typeobject: Cyclone rejects Fast DDS's TYPE_INFORMATION and never matches (docs/dds notes).
    add_custom_command(OUTPUT ${gen} ${out}/${stem}.h ${out}/${stem}PubSubTypes.h
      COMMAND ${CMAKE_COMMAND} -E make_directory ${out}
      COMMAND ${FASTDDSGEN} -replace -cs -d ${out} ${idl_abs}
      DEPENDS ${idl_abs}
      COMMENT "fastddsgen ${stem}.idl"
      VERBATIM)
    add_library(${name}_fastdds STATIC ${gen})
    target_include_directories(${name}_fastdds SYSTEM PUBLIC ${out})
    target_link_libraries(${name}_fastdds PUBLIC fastrtps fastcdr)
  endif()
  if(DNMAP_WITH_CYCLONEDDS)
    set(out ${CMAKE_CURRENT_BINARY_DIR}/${name}_cyclone)
    # idlc writes next to the binary dir of the calling directory; run it by hand into our own dir.
    add_custom_command(OUTPUT ${out}/${stem}.c ${out}/${stem}.h
      COMMAND ${CMAKE_COMMAND} -E make_directory ${out}
      COMMAND ${IDLC} -o ${out} ${idl_abs}
      DEPENDS ${idl_abs}
      COMMENT "idlc ${stem}.idl"
      VERBATIM)
    add_library(${name}_cyclone STATIC ${out}/${stem}.c)
    target_include_directories(${name}_cyclone SYSTEM PUBLIC ${out})
    target_link_libraries(${name}_cyclone PUBLIC CycloneDDS::ddsc)
  endif()
endfunction()
