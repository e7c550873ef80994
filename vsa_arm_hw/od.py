"""The object dictionary of one CiA 402 drive, as far as the bridge uses it.

Both sides build it here: the bridge's canopen RemoteNode (SDO client: it
needs the data types to encode values) and the simulated drive's LocalNode
(SDO server). A real drive has many more objects (its EDS); these are the
ones the bridge reads or writes, with the standard types and access.
"""

from canopen import objectdictionary as odm
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, ObjectDictionary

from . import cia402 as ds

U8, U16, U32 = odm.UNSIGNED8, odm.UNSIGNED16, odm.UNSIGNED32
I8, I16, I32 = odm.INTEGER8, odm.INTEGER16, odm.INTEGER32

DEVICE_TYPE_SERVO = 0x00020000 | ds.PROFILE_402    # CiA 402, servo drive
DEFAULT_TENSION_OBJECT = (0x2200, 0)                # ASSUMPTION, see config/hardware.yaml


def _var(name, index, subindex, data_type, access='rw', default=None, mappable=False):
    v = ODVariable(name, index, subindex)
    v.data_type = data_type
    v.access_type = access
    v.default = default
    v.pdo_mappable = mappable
    return v


def _record(name, index, members, array=False):
    rec = (ODArray if array else ODRecord)(name, index)
    for m in members:
        rec.add_member(m)
    return rec


def _pdo_objects(node_id, kind, number):
    rx = kind == 'rx'
    comm, mapping = (0x1400, 0x1600) if rx else (0x1800, 0x1A00)
    comm += number - 1
    mapping += number - 1
    cob = (0x200 if rx else 0x180) + 0x100 * (number - 1) + node_id
    members = [_var('highest sub-index', comm, 0, U8, 'ro', 5 if not rx else 2),
               _var('COB-ID', comm, 1, U32, 'rw', cob),
               _var('transmission type', comm, 2, U8, 'rw', 255)]
    if not rx:
        members += [_var('inhibit time', comm, 3, U16, 'rw', 0),
                    _var('event timer', comm, 5, U16, 'rw', 0)]
    name = f'{"R" if rx else "T"}PDO{number}'
    entries = [_var('number of mapped objects', mapping, 0, U8, 'rw', 0)]
    entries += [_var(f'mapped object {i}', mapping, i, U32, 'rw', 0) for i in range(1, 9)]
    return (_record(f'{name} communication parameter', comm, members),
            _record(f'{name} mapping parameter', mapping, entries))


def drive_object_dictionary(node_id: int, tension_object=DEFAULT_TENSION_OBJECT,
                            rated_torque_mnm: int = 90) -> ObjectDictionary:
    """The dictionary of drive ``node_id`` (1-127); ``tension_object`` (index, sub)
    is the INTEGER16 input the tension sensor is wired to, or None."""
    if not 1 <= node_id <= 127:
        raise ValueError(f'CANopen node id must be in 1..127, got {node_id}')
    od = ObjectDictionary()
    od.node_id = node_id
    add = od.add_object
    add(_var('device type', ds.DEVICE_TYPE, 0, U32, 'ro', DEVICE_TYPE_SERVO))
    add(_var('error register', ds.ERROR_REGISTER, 0, U8, 'ro', 0, mappable=True))
    add(_var('COB-ID SYNC', 0x1005, 0, U32, 'rw', 0x80))
    add(_var('communication cycle period', ds.COMM_CYCLE_PERIOD, 0, U32, 'rw', 0))
    add(_record('consumer heartbeat time', ds.HEARTBEAT_CONSUMER, [
        _var('highest sub-index', ds.HEARTBEAT_CONSUMER, 0, U8, 'ro', 1),
        _var('consumer heartbeat time 1', ds.HEARTBEAT_CONSUMER, 1, U32, 'rw', 0)], array=True))
    add(_var('producer heartbeat time', ds.HEARTBEAT_PRODUCER, 0, U16, 'rw', 0))
    add(_record('identity', 0x1018, [
        _var('highest sub-index', 0x1018, 0, U8, 'ro', 1),
        _var('vendor id', 0x1018, 1, U32, 'ro', 0)]))
    for kind in ('rx', 'tx'):
        for number in (1, 2, 3, 4):
            for obj in _pdo_objects(node_id, kind, number):
                add(obj)
    add(_var('abort connection option code', ds.ABORT_CONNECTION_OPTION, 0, I16, 'rw', 1))
    add(_var('error code', ds.ERROR_CODE, 0, U16, 'ro', 0, mappable=True))
    add(_var('controlword', ds.CONTROLWORD, 0, U16, 'rw', 0, mappable=True))
    add(_var('statusword', ds.STATUSWORD, 0, U16, 'ro', 0, mappable=True))
    add(_var('quick stop option code', ds.QUICK_STOP_OPTION, 0, I16, 'rw', 2))
    add(_var('fault reaction option code', ds.FAULT_REACTION_OPTION, 0, I16, 'rw', 0))
    add(_var('modes of operation', ds.MODES_OF_OPERATION, 0, I8, 'rw', 0, mappable=True))
    add(_var('modes of operation display', ds.MODES_OF_OPERATION_DISPLAY, 0, I8, 'ro', 0,
             mappable=True))
    add(_var('position actual value', ds.POSITION_ACTUAL, 0, I32, 'ro', 0, mappable=True))
    add(_var('following error window', ds.FOLLOWING_ERROR_WINDOW, 0, U32, 'rw', 0xFFFFFFFF))
    add(_var('following error time out', ds.FOLLOWING_ERROR_TIMEOUT, 0, U16, 'rw', 0))
    add(_var('target torque', ds.TARGET_TORQUE, 0, I16, 'rw', 0, mappable=True))
    add(_var('max torque', ds.MAX_TORQUE, 0, U16, 'rw', 1000))
    add(_var('motor rated torque', ds.MOTOR_RATED_TORQUE, 0, U32, 'rw', rated_torque_mnm))
    add(_var('torque actual value', ds.TORQUE_ACTUAL, 0, I16, 'ro', 0, mappable=True))
    add(_var('target position', ds.TARGET_POSITION, 0, I32, 'rw', 0, mappable=True))
    add(_record('software position limit', ds.SOFTWARE_POSITION_LIMIT, [
        _var('highest sub-index', ds.SOFTWARE_POSITION_LIMIT, 0, U8, 'ro', 2),
        _var('min position limit', ds.SOFTWARE_POSITION_LIMIT, 1, I32, 'rw', -(1 << 31)),
        _var('max position limit', ds.SOFTWARE_POSITION_LIMIT, 2, I32, 'rw', (1 << 31) - 1)]))
    add(_var('quick stop deceleration', ds.QUICK_STOP_DECELERATION, 0, U32, 'rw', 0x7FFFFFFF))
    add(_record('additional position actual value', ds.ADDITIONAL_POSITION_ACTUAL, [
        _var('highest sub-index', ds.ADDITIONAL_POSITION_ACTUAL, 0, U8, 'ro', 1),
        _var('additional position actual value 1', ds.ADDITIONAL_POSITION_ACTUAL, 1, I32,
             'ro', 0, mappable=True)], array=True))
    add(_var('supported drive modes', ds.SUPPORTED_DRIVE_MODES, 0, U32, 'ro',
             ds.SUPPORTED_MODES_BITS[ds.MODE_CSP] | ds.SUPPORTED_MODES_BITS[ds.MODE_CST]))
    if tension_object is not None:
        index, subindex = tension_object
        if subindex:
            add(_record('tension input', index, [
                _var('highest sub-index', index, 0, U8, 'ro', subindex),
                _var('tension input', index, subindex, I16, 'ro', 0, mappable=True)]))
        else:
            add(_var('tension input', index, 0, I16, 'ro', 0, mappable=True))
    return od


def mappable(od: ObjectDictionary, index: int, subindex: int):
    """The ODVariable at (index, subindex) if it may be mapped to a PDO, else None."""
    try:
        obj = od[index]
        if not isinstance(obj, ODVariable):
            obj = obj[subindex]
    except KeyError:
        return None
    return obj if obj.pdo_mappable else None
