/*
 * od_table.h -- the drive's object dictionary, the ONE table from which both the C
 * dictionary (od.c) and the EDS (co-eds, daemons/canopen/grind-drive.eds) are made.
 *
 * CO_OD_TABLE(X, H) expands
 *   H(index, object type, name)       once before the sub-indices of an ARRAY/RECORD
 *   X(sym, index, sub, type, access, pdo, default, low, high, nodeid, string, name)
 * with
 *   sym      the row's C name (CO_<sym> in od.h's enum)
 *   type     CiA 301 data type: U8 U16 U32 I8 I16 I32 VSTR (VISIBLE_STRING)
 *   access   RO RW WO CONST
 *   pdo      0 not mappable, 1 mappable (RPDO if writable, TPDO if readable)
 *   low/high the value range (LIM_NONE: the type's range)
 *   nodeid   1: the default is default + node id ($NODEID+default in the EDS)
 *   string   the default of a VSTR (NULL otherwise); a VSTR's `high` is its maximum length
 * Rows are sorted by index, then sub-index (od.c checks it at start).
 *
 * Scaling (docs/canopen.md): linear axes 1 inc = 0.1 um (10 000 inc/mm), the spindle
 * 65 536 inc/rev; velocities in inc/s; accelerations in inc/s^2.
 */
#ifndef CO_OD_TABLE_H
#define CO_OD_TABLE_H

#define CO_LIM_NONE 1, 0

/* A PDO's communication record. RPDO: sub 0..2; TPDO: 0..3, 5, 6 (4 is reserved). */
#define CO_RPDO_COMM(X, H, n, cob, tt)                                                     \
  H(0x13FF + n, REC, "RPDO " #n " communication parameter")                                \
  X(RPDO##n##_N, 0x13FF + n, 0, U8, CONST, 0, 2, CO_LIM_NONE, 0, NULL, "Highest sub-index supported") \
  X(RPDO##n##_COBID, 0x13FF + n, 1, U32, RW, 0, cob, CO_LIM_NONE, 1, NULL, "COB-ID used by RPDO") \
  X(RPDO##n##_TT, 0x13FF + n, 2, U8, RW, 0, tt, CO_LIM_NONE, 0, NULL, "Transmission type")
#define CO_TPDO_COMM(X, H, n, cob, tt)                                                     \
  H(0x17FF + n, REC, "TPDO " #n " communication parameter")                                \
  X(TPDO##n##_N, 0x17FF + n, 0, U8, CONST, 0, 6, CO_LIM_NONE, 0, NULL, "Highest sub-index supported") \
  X(TPDO##n##_COBID, 0x17FF + n, 1, U32, RW, 0, cob, CO_LIM_NONE, 1, NULL, "COB-ID used by TPDO") \
  X(TPDO##n##_TT, 0x17FF + n, 2, U8, RW, 0, tt, CO_LIM_NONE, 0, NULL, "Transmission type")  \
  X(TPDO##n##_INHIBIT, 0x17FF + n, 3, U16, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Inhibit time") \
  X(TPDO##n##_EVENT, 0x17FF + n, 5, U16, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Event timer")    \
  X(TPDO##n##_SYNCSTART, 0x17FF + n, 6, U8, RW, 0, 0, 0, 240, 0, NULL, "SYNC start value")
/* A PDO's mapping array: sub 0 (number mapped, 0..8) and 8 entries. */
#define CO_PDO_MAP(X, H, P, base, n, cnt, m1, m2)                                          \
  H(base + n - 1, REC, #P " " #n " mapping parameter")                                     \
  X(P##n##_MAPN, base + n - 1, 0, U8, RW, 0, cnt, 0, 8, 0, NULL, "Number of mapped objects") \
  X(P##n##_MAP1, base + n - 1, 1, U32, RW, 0, m1, CO_LIM_NONE, 0, NULL, "Mapping entry 1") \
  X(P##n##_MAP2, base + n - 1, 2, U32, RW, 0, m2, CO_LIM_NONE, 0, NULL, "Mapping entry 2") \
  X(P##n##_MAP3, base + n - 1, 3, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Mapping entry 3")  \
  X(P##n##_MAP4, base + n - 1, 4, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Mapping entry 4")  \
  X(P##n##_MAP5, base + n - 1, 5, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Mapping entry 5")  \
  X(P##n##_MAP6, base + n - 1, 6, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Mapping entry 6")  \
  X(P##n##_MAP7, base + n - 1, 7, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Mapping entry 7")  \
  X(P##n##_MAP8, base + n - 1, 8, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Mapping entry 8")

#define CO_OD_TABLE(X, H)                                                                  \
  X(DEVICE_TYPE, 0x1000, 0, U32, RO, 0, 0x00020192, CO_LIM_NONE, 0, NULL, "Device type")  \
  X(ERROR_REGISTER, 0x1001, 0, U8, RO, 1, 0, CO_LIM_NONE, 0, NULL, "Error register")      \
  H(0x1003, ARR, "Pre-defined error field")                                                \
  X(ERRHIST_N, 0x1003, 0, U8, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Number of errors")                 \
  X(ERRHIST1, 0x1003, 1, U32, RO, 0, 0, CO_LIM_NONE, 0, NULL, "Standard error field 1")    \
  X(ERRHIST2, 0x1003, 2, U32, RO, 0, 0, CO_LIM_NONE, 0, NULL, "Standard error field 2")    \
  X(ERRHIST3, 0x1003, 3, U32, RO, 0, 0, CO_LIM_NONE, 0, NULL, "Standard error field 3")    \
  X(ERRHIST4, 0x1003, 4, U32, RO, 0, 0, CO_LIM_NONE, 0, NULL, "Standard error field 4")    \
  X(SYNC_COBID, 0x1005, 0, U32, RW, 0, 0x80, CO_LIM_NONE, 0, NULL, "COB-ID SYNC message")  \
  X(COMM_CYCLE, 0x1006, 0, U32, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Communication cycle period") \
  X(DEVICE_NAME, 0x1008, 0, VSTR, CONST, 0, 0, 0, 24, 0, "grind-drive", "Manufacturer device name") \
  X(HW_VERSION, 0x1009, 0, VSTR, CONST, 0, 0, 0, 24, 0, "sim-1", "Manufacturer hardware version") \
  X(SW_VERSION, 0x100A, 0, VSTR, CONST, 0, 0, 0, 24, 0, "libgrind 0.1.0", "Manufacturer software version") \
  X(EMCY_COBID, 0x1014, 0, U32, RW, 0, 0x80, CO_LIM_NONE, 1, NULL, "COB-ID EMCY")        \
  X(EMCY_INHIBIT, 0x1015, 0, U16, RW, 0, 0, CO_LIM_NONE, 0, NULL, "Inhibit time EMCY")     \
  H(0x1016, ARR, "Consumer heartbeat time")                                                \
  X(HB_CONS_N, 0x1016, 0, U8, CONST, 0, 1, CO_LIM_NONE, 0, NULL, "Highest sub-index supported") \
  X(HB_CONS1, 0x1016, 1, U32, RW, 0, 0, 0, 0x007FFFFF, 0, NULL, "Consumer heartbeat time 1") \
  X(HB_PROD, 0x1017, 0, U16, RW, 0, 100, CO_LIM_NONE, 0, NULL, "Producer heartbeat time") \
  H(0x1018, REC, "Identity object")                                                        \
  X(ID_N, 0x1018, 0, U8, CONST, 0, 4, CO_LIM_NONE, 0, NULL, "Highest sub-index supported") \
  X(ID_VENDOR, 0x1018, 1, U32, RO, 0, 0x00000000, CO_LIM_NONE, 0, NULL, "Vendor-ID")      \
  X(ID_PRODUCT, 0x1018, 2, U32, RO, 0, 0x00470402, CO_LIM_NONE, 0, NULL, "Product code")  \
  X(ID_REVISION, 0x1018, 3, U32, RO, 0, 0x00010000, CO_LIM_NONE, 0, NULL, "Revision number") \
  X(ID_SERIAL, 0x1018, 4, U32, RO, 0, 0, CO_LIM_NONE, 0, NULL, "Serial number")           \
  CO_RPDO_COMM(X, H, 1, 0x200, 255)                                                        \
  CO_RPDO_COMM(X, H, 2, 0x300, 255)                                                        \
  CO_RPDO_COMM(X, H, 3, 0x400, 1)                                                          \
  CO_RPDO_COMM(X, H, 4, 0x500, 1)                                                          \
  CO_PDO_MAP(X, H, RPDO, 0x1600, 1, 1, 0x60400010, 0)                                      \
  CO_PDO_MAP(X, H, RPDO, 0x1600, 2, 1, 0x60600008, 0)                                      \
  CO_PDO_MAP(X, H, RPDO, 0x1600, 3, 1, 0x607A0020, 0)                                      \
  CO_PDO_MAP(X, H, RPDO, 0x1600, 4, 1, 0x60FF0020, 0)                                      \
  CO_TPDO_COMM(X, H, 1, 0x40000180, 1)                                                     \
  CO_TPDO_COMM(X, H, 2, 0x40000280, 1)                                                     \
  CO_TPDO_COMM(X, H, 3, 0xC0000380, 254)                                                   \
  CO_TPDO_COMM(X, H, 4, 0xC0000480, 254)                                                   \
  CO_PDO_MAP(X, H, TPDO, 0x1A00, 1, 2, 0x60410010, 0x60610008)                             \
  CO_PDO_MAP(X, H, TPDO, 0x1A00, 2, 2, 0x60640020, 0x606C0020)                             \
  CO_PDO_MAP(X, H, TPDO, 0x1A00, 3, 2, 0x603F0010, 0x60F40020)                             \
  CO_PDO_MAP(X, H, TPDO, 0x1A00, 4, 0, 0, 0)                                               \
  X(AXIS_ROLE, 0x2000, 0, U8, RO, 0, 0, 0, 3, 0, NULL, "Axis role (0 X, 1 Y, 2 Z, 3 spindle)") \
  X(USER_TAG, 0x2001, 0, VSTR, RW, 0, 0, 0, 24, 0, "", "User tag")                         \
  X(INC_PER_UNIT, 0x2002, 0, U32, RO, 0, 10000, CO_LIM_NONE, 0, NULL, "Increments per mm (spindle: per revolution)") \
  X(INJECT_FAULT, 0x2003, 0, U16, WO, 0, 0, 0x1000, 0xFFFF, 0, NULL, "Inject fault (error code)") \
  X(ABORT_CONN_OPT, 0x6007, 0, I16, RW, 0, 3, 0, 3, 0, NULL, "Abort connection option code") \
  X(ERROR_CODE, 0x603F, 0, U16, RO, 1, 0, CO_LIM_NONE, 0, NULL, "Error code")              \
  X(CONTROLWORD, 0x6040, 0, U16, RW, 1, 0, CO_LIM_NONE, 0, NULL, "Controlword")            \
  X(STATUSWORD, 0x6041, 0, U16, RO, 1, 0x0240, CO_LIM_NONE, 0, NULL, "Statusword")              \
  X(QUICKSTOP_OPT, 0x605A, 0, I16, RW, 0, 2, 0, 6, 0, NULL, "Quick stop option code")      \
  X(FAULT_REACT_OPT, 0x605E, 0, I16, RW, 0, 2, 0, 2, 0, NULL, "Fault reaction option code") \
  X(MODES, 0x6060, 0, I8, RW, 1, 8, CO_LIM_NONE, 0, NULL, "Modes of operation")            \
  X(MODES_DISPLAY, 0x6061, 0, I8, RO, 1, 8, CO_LIM_NONE, 0, NULL, "Modes of operation display") \
  X(POS_ACTUAL, 0x6064, 0, I32, RO, 1, 0, CO_LIM_NONE, 0, NULL, "Position actual value")   \
  X(FE_WINDOW, 0x6065, 0, U32, RW, 0, 1000, CO_LIM_NONE, 0, NULL, "Following error window") \
  X(FE_TIMEOUT, 0x6066, 0, U16, RW, 0, 10, CO_LIM_NONE, 0, NULL, "Following error time out") \
  X(VEL_ACTUAL, 0x606C, 0, I32, RO, 1, 0, CO_LIM_NONE, 0, NULL, "Velocity actual value")   \
  X(TARGET_POS, 0x607A, 0, I32, RW, 1, 0, CO_LIM_NONE, 0, NULL, "Target position")         \
  H(0x607D, ARR, "Software position limit")                                                \
  X(SWLIM_N, 0x607D, 0, U8, CONST, 0, 2, CO_LIM_NONE, 0, NULL, "Highest sub-index supported") \
  X(SWLIM_MIN, 0x607D, 1, I32, RW, 0, -10000000, CO_LIM_NONE, 0, NULL, "Min position limit") \
  X(SWLIM_MAX, 0x607D, 2, I32, RW, 0, 10000000, CO_LIM_NONE, 0, NULL, "Max position limit") \
  X(QS_DECEL, 0x6085, 0, U32, RW, 0, 50000000, 1, 0x7FFFFFFF, 0, NULL, "Quick stop deceleration") \
  H(0x60C2, REC, "Interpolation time period")                                              \
  X(IP_N, 0x60C2, 0, U8, CONST, 0, 2, CO_LIM_NONE, 0, NULL, "Highest sub-index supported") \
  X(IP_VALUE, 0x60C2, 1, U8, RW, 0, 10, CO_LIM_NONE, 0, NULL, "Interpolation time period value") \
  X(IP_INDEX, 0x60C2, 2, I8, RW, 0, -3, -6, 0, 0, NULL, "Interpolation time index")        \
  X(FE_ACTUAL, 0x60F4, 0, I32, RO, 1, 0, CO_LIM_NONE, 0, NULL, "Following error actual value") \
  X(TARGET_VEL, 0x60FF, 0, I32, RW, 1, 0, CO_LIM_NONE, 0, NULL, "Target velocity")         \
  X(SUPPORTED_MODES, 0x6502, 0, U32, RO, 0, 0x00000180, CO_LIM_NONE, 0, NULL, "Supported drive modes")

#endif /* CO_OD_TABLE_H */
