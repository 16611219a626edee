/*
 * kinova_emu.c: an emulated Kinova Gen2 SDK command layer for assistio.
 *
 * A driver loads this library with ctypes.CDLL exactly as it would load
 * Kinova.API.USBCommandLayerUbuntu.so: same exported names, same C signatures
 * (the SDK's C++ references are pointers at the ABI level), same struct layouts
 * and the SDK's return conventions (NO_ERROR_KINOVA = 1). Nothing here knows
 * the robot: every call is forwarded to a backend, a table of C function
 * pointers that the Python emulator registers at run time with
 * AssistioEmuRegister. Without a backend every function returns
 * ERROR_LOAD_COMM_DLL (2002), as the SDK does without its communication layer.
 *
 * Written from the public SDK documentation (field names and order, enum
 * values, error codes); no Kinova header is included or copied.
 */

#include <pthread.h>
#include <stddef.h>
#include <string.h>

#define ASSISTIO_EMU_ABI 1
#define NO_ERROR_KINOVA 1
#define ERROR_LOAD_COMM_DLL 2002
#define ERROR_INVALID_PARAM 2100
#define MAX_KINOVA_DEVICE 20
#define SERIAL_LENGTH 20
#define API_VERSION_COUNT 3

/* The SDK's enums (POSITION_TYPE, HAND_MODE) are plain C++ enums: int-sized. */
typedef struct { float X, Y, Z, ThetaX, ThetaY, ThetaZ; } CartesianInfo;
typedef struct {
    float Actuator1, Actuator2, Actuator3, Actuator4, Actuator5, Actuator6, Actuator7;
} AngularInfo;
typedef struct { float Finger1, Finger2, Finger3; } FingersPosition;
typedef struct { AngularInfo Actuators; FingersPosition Fingers; } AngularPosition;
typedef struct { CartesianInfo Coordinates; FingersPosition Fingers; } CartesianPosition;
typedef struct {
    float speedParameter1, speedParameter2, speedParameter3;
    float forceParameter1, forceParameter2, forceParameter3;
    float accelerationParameter1, accelerationParameter2, accelerationParameter3;
} Limitation;
typedef struct {
    int Type; /* POSITION_TYPE */
    float Delay;
    CartesianInfo CartesianPosition;
    AngularInfo Actuators;
    int HandMode; /* HAND_MODE */
    FingersPosition Fingers;
} UserPosition;
typedef struct {
    UserPosition Position;
    int LimitationsActive;
    int SynchroType;
    Limitation Limitations;
} TrajectoryPoint;
typedef struct {
    unsigned int TrajectoryCount;
    float UsedPercentage;
    unsigned int MaxSize;
} TrajectoryFIFO;
typedef struct {
    char SerialNumber[SERIAL_LENGTH];
    char Model[SERIAL_LENGTH];
    int VersionMajor, VersionMinor, VersionRelease;
    int DeviceType;
    int DeviceID;
} KinovaDevice;

_Static_assert(sizeof(UserPosition) == 76, "UserPosition layout");
_Static_assert(sizeof(TrajectoryPoint) == 120, "TrajectoryPoint layout");
_Static_assert(sizeof(KinovaDevice) == 60, "KinovaDevice layout");

/* What Get{Angular,Cartesian}Quantity reads: one callback serves each family. */
enum { ANGULAR_POSITION_Q, ANGULAR_VELOCITY_Q, ANGULAR_FORCE_Q, ANGULAR_CURRENT_Q,
       ANGULAR_COMMAND_Q };
enum { CARTESIAN_POSITION_Q, CARTESIAN_FORCE_Q, CARTESIAN_COMMAND_Q };

/* The functions without arguments, in table order. */
#define ASSISTIO_VOID_FUNCTIONS(X) \
    X(InitAPI) X(CloseAPI) X(RefresDevicesList) X(StartControlAPI) X(StopControlAPI) \
    X(SetAngularControl) X(SetCartesianControl) X(MoveHome) X(InitFingers) \
    X(EraseAllTrajectories)

/* The backend table; emulator.py declares the same layout with ctypes. */
struct assistio_emu_backend {
    int abi;
    int size;
#define ASSISTIO_SLOT(name) int (*name)(void);
    ASSISTIO_VOID_FUNCTIONS(ASSISTIO_SLOT)
#undef ASSISTIO_SLOT
    int (*GetDevices)(KinovaDevice *devices, int capacity, int *result);
    int (*SetActiveDevice)(const KinovaDevice *device);
    int (*SendTrajectory)(const TrajectoryPoint *point, int advance);
    int (*GetGlobalTrajectoryInfo)(TrajectoryFIFO *fifo);
    int (*GetControlType)(int *type);
    int (*GetAngular)(int quantity, AngularPosition *out);
    int (*GetCartesian)(int quantity, CartesianPosition *out);
    int (*GetAPIVersion)(int *version);
};

static struct assistio_emu_backend backend;
static int registered;
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

/* Copy the table once per call so a concurrent re-registration never tears it. */
static int current(struct assistio_emu_backend *out)
{
    pthread_mutex_lock(&lock);
    int ok = registered;
    if (ok) *out = backend;
    pthread_mutex_unlock(&lock);
    return ok;
}

#define API __attribute__((visibility("default")))

/* Install (or, with NULL, remove) the backend; refuses a table of another layout. */
API int AssistioEmuRegister(const struct assistio_emu_backend *table)
{
    if (table != NULL && (table->abi != ASSISTIO_EMU_ABI || table->size != (int)sizeof *table))
        return ERROR_INVALID_PARAM;
    pthread_mutex_lock(&lock);
    registered = table != NULL;
    if (registered) backend = *table;
    pthread_mutex_unlock(&lock);
    return NO_ERROR_KINOVA;
}

#define FORWARD(call)                                   \
    struct assistio_emu_backend b;                      \
    if (!current(&b)) return ERROR_LOAD_COMM_DLL;       \
    return b.call

#define ASSISTIO_EXPORT(name) API int name(void) { FORWARD(name()); }
ASSISTIO_VOID_FUNCTIONS(ASSISTIO_EXPORT)
#undef ASSISTIO_EXPORT

/* Returns the device count and reports the error code in *result. */
API int GetDevices(KinovaDevice devices[MAX_KINOVA_DEVICE], int *result)
{
    struct assistio_emu_backend b;
    if (!current(&b)) {
        if (result != NULL) *result = ERROR_LOAD_COMM_DLL;
        return 0;
    }
    if (devices == NULL || result == NULL) {
        if (result != NULL) *result = ERROR_INVALID_PARAM;
        return 0;
    }
    return b.GetDevices(devices, MAX_KINOVA_DEVICE, result);
}

API int SetActiveDevice(KinovaDevice device) { FORWARD(SetActiveDevice(&device)); }
API int SendBasicTrajectory(TrajectoryPoint command) { FORWARD(SendTrajectory(&command, 0)); }
API int SendAdvanceTrajectory(TrajectoryPoint command) { FORWARD(SendTrajectory(&command, 1)); }

#define CHECKED(ptr, call)                              \
    struct assistio_emu_backend b;                      \
    if (!current(&b)) return ERROR_LOAD_COMM_DLL;       \
    if ((ptr) == NULL) return ERROR_INVALID_PARAM;      \
    return b.call

API int GetGlobalTrajectoryInfo(TrajectoryFIFO *response) { CHECKED(response, GetGlobalTrajectoryInfo(response)); }
API int GetControlType(int *response) { CHECKED(response, GetControlType(response)); }
API int GetAPIVersion(int response[API_VERSION_COUNT]) { CHECKED(response, GetAPIVersion(response)); }
API int GetAngularPosition(AngularPosition *response) { CHECKED(response, GetAngular(ANGULAR_POSITION_Q, response)); }
API int GetAngularVelocity(AngularPosition *response) { CHECKED(response, GetAngular(ANGULAR_VELOCITY_Q, response)); }
API int GetAngularForce(AngularPosition *response) { CHECKED(response, GetAngular(ANGULAR_FORCE_Q, response)); }
API int GetAngularCurrent(AngularPosition *response) { CHECKED(response, GetAngular(ANGULAR_CURRENT_Q, response)); }
API int GetAngularCommand(AngularPosition *response) { CHECKED(response, GetAngular(ANGULAR_COMMAND_Q, response)); }
API int GetCartesianPosition(CartesianPosition *response) { CHECKED(response, GetCartesian(CARTESIAN_POSITION_Q, response)); }
API int GetCartesianForce(CartesianPosition *response) { CHECKED(response, GetCartesian(CARTESIAN_FORCE_Q, response)); }
API int GetCartesianCommand(CartesianPosition *response) { CHECKED(response, GetCartesian(CARTESIAN_COMMAND_Q, response)); }
