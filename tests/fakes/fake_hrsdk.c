/* A stand-in for HIWIN's proprietary libHRSDK.so, for testing twin.real.hrsdk's ctypes binding only.
 * It keeps just enough state (mode, servo, joints, a pending PTP target, digital outputs, a jaw) for
 * the binding's behaviour to be observable, and counts every call so a test can prove what was sent.
 * Signatures follow HIWIN's public HRSDK.h. */
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

static int hrss_mode = 3, motor = 1, alarm_count = 0, polls_left = 0, override_ratio = 100;
static uint64_t alarm = 0;
static double joints[6] = {0, 0, 0, 0, -90, 0}, target[6];
static bool outputs[64];
static double object_width_mm = 0.0; /* 0: nothing between the jaws */
static int calls_ptp = 0, calls_abort = 0;

int fake_set(int mode, int servo, int alarm_code) {
    hrss_mode = mode; motor = servo; alarm = (uint64_t)alarm_code; alarm_count = alarm_code ? 1 : 0;
    return 0;
}
void fake_set_object(double width_mm) { object_width_mm = width_mm; }
int fake_ptp_calls(void) { return calls_ptp; }
int fake_abort_calls(void) { return calls_abort; }
int fake_override(void) { return override_ratio; }

int open_connection(const char *address, int level, void *callback) {
    (void)callback;
    return (strcmp(address, "127.0.0.1") == 0 && level == 1) ? 7 : -1;
}
int disconnect(int h) { (void)h; return 0; }
int get_hrss_mode(int h) { (void)h; return hrss_mode; }
int get_motor_state(int h) { (void)h; return motor; }
int set_operation_mode(int h, int mode) { (void)h; return mode == 1 ? 0 : 4000; }
int set_override_ratio(int h, int ratio) { (void)h; override_ratio = ratio; return 0; }
int get_override_ratio(int h) { (void)h; return override_ratio; }
int get_current_joint(int h, double *out) {
    if (h != 7) return 9999;
    memcpy(out, joints, sizeof joints);
    return 0;
}
int ptp_axis(int h, int mode, double *p) {
    (void)h; (void)mode;
    if (hrss_mode != 3) return 4000;
    if (!motor) return 4001;
    calls_ptp++;
    memcpy(target, p, sizeof target);
    polls_left = 3;
    return 0;
}
int get_motion_state(int h) {
    (void)h;
    if (polls_left > 0 && --polls_left == 0) memcpy(joints, target, sizeof joints);
    return polls_left > 0 ? 2 : 1;
}
int motion_abort(int h) { (void)h; calls_abort++; polls_left = 0; return 0; }
int get_alarm_code(int h, int *count, uint64_t *codes) {
    (void)h; *count = alarm_count; if (alarm_count) codes[0] = alarm; return 0;
}
int set_digital_output(int h, int index, bool value) {
    (void)h;
    if (index < 1 || index >= 64) return 2004;
    outputs[index] = value;
    return 0;
}
int eg_get_status_position(int h, int *type, bool *detecting, char *status, char *position, bool *connected) {
    (void)h;
    double stroke = 32.0;
    if (outputs[1]) stroke = object_width_mm > 1.0 ? object_width_mm - 1.0 : 0.0;
    *type = 1; *detecting = true; *connected = true;
    strcpy(status, outputs[1] ? "grip" : "open");
    sprintf(position, "%.2f", stroke);
    return 0;
}
