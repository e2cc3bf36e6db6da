# The committed EDS equals co-eds --eds (both come from daemons/canopen/od_table.h).
execute_process(COMMAND ${EDS_TOOL} --eds OUTPUT_VARIABLE made RESULT_VARIABLE rc)
if(NOT rc EQUAL 0)
  message(FATAL_ERROR "co-eds --eds failed: ${rc}")
endif()
file(READ ${EDS_FILE} committed)
if(NOT made STREQUAL committed)
  message(FATAL_ERROR "${EDS_FILE} is not what co-eds makes: regenerate it with co-eds --eds")
endif()
