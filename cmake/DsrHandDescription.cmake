# Generates the body of `inline HandDescription default_hand_description()` from the "hand" section of the
# robot description JSON (string(JSON), no JSON library in C++). Included by DsrDescription.cmake.

# Appends `lhs[k] = value;` for each element of the JSON number array at <path>, checking its length.
function(_dsr_hand_array body_var lhs expected_len json)
  string(JSON len ERROR_VARIABLE err LENGTH "${json}" ${ARGN})
  if(err OR NOT len EQUAL expected_len)
    string(JOIN "." where ${ARGN})
    message(FATAL_ERROR "${DSR_HAND_JSON_PATH}: ${where}: expected an array of ${expected_len} numbers")
  endif()
  set(body "${${body_var}}")
  math(EXPR last "${len} - 1")
  foreach(k RANGE ${last})
    string(JSON v GET "${json}" ${ARGN} ${k})
    string(APPEND body "  ${lhs}[${k}] = ${v};\n")
  endforeach()
  set(${body_var} "${body}" PARENT_SCOPE)
endfunction()

function(_dsr_hand_number body_var lhs json)
  string(JSON v ERROR_VARIABLE err GET "${json}" ${ARGN})
  string(JSON t ERROR_VARIABLE err2 TYPE "${json}" ${ARGN})
  if(err OR NOT t STREQUAL "NUMBER")
    string(JOIN "." where ${ARGN})
    message(FATAL_ERROR "${DSR_HAND_JSON_PATH}: ${where}: expected a number")
  endif()
  set(${body_var} "${${body_var}}  ${lhs} = ${v};\n" PARENT_SCOPE)
endfunction()

function(dsr_generate_hand_body out_var json)
  if(DEFINED json_path)  # the caller's (dsr_generate_description) file path, for error messages
    set(DSR_HAND_JSON_PATH "${json_path}")
  else()
    set(DSR_HAND_JSON_PATH "robot description")
  endif()
  string(JSON num_fingers ERROR_VARIABLE err LENGTH "${json}" hand fingers)
  if(err OR NOT num_fingers EQUAL 4)
    message(FATAL_ERROR "${DSR_HAND_JSON_PATH}: hand.fingers: expected 4 fingers (thumb, index, middle, ring)")
  endif()
  set(body "")
  foreach(f RANGE 3)
    set(F "hand.fingers[${f}]")
    _dsr_hand_array(body "${F}.T_base_to_root.pos" 3 "${json}" hand fingers ${f} base pos)
    _dsr_hand_array(body "${F}.T_base_to_root.quat_wxyz" 4 "${json}" hand fingers ${f} base quat_wxyz)
    _dsr_hand_array(body "${F}.tip" 3 "${json}" hand fingers ${f} tip)
    string(JSON num_joints ERROR_VARIABLE err LENGTH "${json}" hand fingers ${f} joints)
    if(err OR NOT num_joints EQUAL 4)
      message(FATAL_ERROR "${DSR_HAND_JSON_PATH}: hand.fingers.${f}.joints: expected 4 joints")
    endif()
    foreach(j RANGE 3)
      set(JJ "${F}.joints[${j}]")
      _dsr_hand_array(body "${JJ}.pos" 3 "${json}" hand fingers ${f} joints ${j} pos)
      _dsr_hand_array(body "${JJ}.axis" 3 "${json}" hand fingers ${f} joints ${j} axis)
      _dsr_hand_number(body "${JJ}.q_min" "${json}" hand fingers ${f} joints ${j} q_min)
      _dsr_hand_number(body "${JJ}.q_max" "${json}" hand fingers ${f} joints ${j} q_max)
    endforeach()
  endforeach()
  _dsr_hand_array(body "hand.T_hand_to_flange.pos" 3 "${json}" hand mount T_hand_to_flange pos)
  _dsr_hand_array(body "hand.T_hand_to_flange.quat_wxyz" 4 "${json}" hand mount T_hand_to_flange quat_wxyz)

  set(${out_var} "/// The hand description compiled in from the project's robot description file.
inline HandDescription default_hand_description() {
  HandDescription hand;
${body}  return hand;
}
" PARENT_SCOPE)
endfunction()
