/* Behaviour of docs/serial-protocol.md "Behaviour of the Nano": DRIVE handling, command
 * watchdog, wheel-speed loop, encoder stall, battery faults. */
#include "control.h"

#include <avr/io.h>

#include "battery.h"
#include "convert.h"
#include "encoder.h"
#include "hard_limits.h"
#include "motor.h"
#include "pid.h"
#include "servo.h"

#define PID_DT 0.005f
/* Speed over the last 4 PID ticks (20 ms): mm/s = counts * 0.110508 / 0.020, where
 * 0.110508 mm = 2*pi*16 mm / (12 counts * 75.81) is the wheel travel per count. */
#define SPEED_WINDOW 4u

static msg_configure_t cfg;
static pid_state_t pid;
static int16_t target_mm_s;  /* mm/s, clamped to +-max_speed */
static int16_t steer_cmd;    /* 0.1 deg, as last commanded */
static int16_t servo_ddeg;   /* 0.1 deg, after trim and limit */
static int16_t meas_mm_s;    /* mm/s, measured */
static uint16_t status, faults, drive_seq, watchdog_trips;
static uint32_t last_drive_ms;
static uint8_t braking;
static int32_t prev_count;
static int16_t window[SPEED_WINDOW];
static uint8_t window_at;
static uint8_t stall_ticks;
static int32_t stall_count;

void control_default_config(msg_configure_t *c)
{
    c->kp = 0.3f;
    c->ki = 3.0f;
    c->kd = 0.0f;
    c->pwm_limit = 255;
    c->max_speed_mm_s = 800;
    c->watchdog_ms = 250;
    c->steer_trim_ddeg = 0;
    c->steer_limit_ddeg = 250;
    c->low_battery_mv = 7250;
}

static int16_t clamp16(int16_t v, int16_t lim)
{
    if (v > lim)
        return lim;
    if (v < -lim)
        return (int16_t)-lim;
    return v;
}

static void steer(int16_t ddeg)
{
    steer_cmd = ddeg;
    servo_ddeg = clamp16((int16_t)(ddeg + cfg.steer_trim_ddeg), cfg.steer_limit_ddeg);
    servo_set_ddeg(servo_ddeg);
}

/* ENABLED cleared, target 0, PWM 0 at once, integrator reset. */
static void disable(void)
{
    target_mm_s = 0;
    status &= (uint16_t)~STATUS_ENABLED;
    pid_idle(&pid, meas_mm_s);
    motor_set(0);
}

static void apply_gains(void)
{
    pid_configure(&pid, cfg.kp, cfg.ki, cfg.kd, cfg.pwm_limit, PID_DT);
}

void control_init(uint8_t cause)
{
    control_default_config(&cfg);
    apply_gains();
    if (cause & _BV(WDRF))
        faults |= FAULT_WDT_RESET;
    if (cause & _BV(BORF))
        faults |= FAULT_BROWNOUT_RESET;
    steer(0);
    disable();
    prev_count = encoder_count();
}

void control_drive(const msg_drive_t *d, uint16_t seq, uint32_t now_ms)
{
    drive_seq = seq;
    last_drive_ms = now_ms;
    if (d->flags & DRIVE_CLEAR_FAULTS)
        faults = 0; /* conditions still present set their bit again at their next check */
    steer(d->steer_ddeg);
    braking = (d->flags & DRIVE_BRAKE) != 0;
    if (!(d->flags & DRIVE_ENABLE) || braking || (faults & FAULT_ENCODER_STALL)) {
        disable();
        if (braking)
            motor_brake();
        return;
    }
    if (!(status & STATUS_ENABLED))
        stall_ticks = 0;
    status |= STATUS_ENABLED;
    target_mm_s = clamp16(d->wheel_speed_mm_s, (int16_t)cfg.max_speed_mm_s);
}

static uint8_t in_range(float g, float hi)
{
    return g >= 0.0f && g <= hi; /* false for NaN; +-inf fail the bound */
}

uint8_t control_configure(const msg_configure_t *c)
{
    if (!in_range(c->kp, 100.0f) || !in_range(c->ki, 1000.0f) || !in_range(c->kd, 10.0f) ||
        c->pwm_limit < 0 || c->pwm_limit > 255 || c->max_speed_mm_s > HARD_MAX_SPEED_MM_S ||
        c->watchdog_ms < HARD_MIN_WATCHDOG_MS || c->watchdog_ms > HARD_MAX_WATCHDOG_MS ||
        c->steer_trim_ddeg < -100 || c->steer_trim_ddeg > 100 || c->steer_limit_ddeg < 0 ||
        c->steer_limit_ddeg > (int16_t)HARD_MAX_STEER_DDEG ||
        c->low_battery_mv < 6000 || c->low_battery_mv > 8400)
        return ACK_OUT_OF_RANGE;
    cfg = *c;
    apply_gains(); /* also clamps the integrator to the new limit */
    target_mm_s = clamp16(target_mm_s, (int16_t)cfg.max_speed_mm_s);
    steer(steer_cmd); /* new trim and limit take effect now */
    status |= STATUS_CONFIGURED;
    return ACK_OK;
}

static void update_speed(void)
{
    int32_t count = encoder_count();
    window[window_at] = (int16_t)(count - prev_count);
    prev_count = count;
    window_at = (uint8_t)((window_at + 1u) % SPEED_WINDOW);
    int16_t sum = 0;
    for (uint8_t i = 0; i < SPEED_WINDOW; i++)
        sum = (int16_t)(sum + window[i]);
    meas_mm_s = convert_speed_mm_s(sum);
}

void control_pid_tick(uint32_t now_ms)
{
    update_speed();
    if ((status & STATUS_ENABLED) && (uint32_t)(now_ms - last_drive_ms) >= cfg.watchdog_ms) {
        watchdog_trips++;
        faults |= FAULT_CMD_TIMEOUT;
        disable();
        braking = 0;
        steer(0); /* centred: the trim position */
    }
    if (!(status & STATUS_ENABLED)) {
        pid_idle(&pid, meas_mm_s);
        if (!braking)
            motor_set(0);
        return;
    }
    /* Told to stand and standing: no residual integral left to creep once the load drops. */
    int16_t pwm = 0;
    if (target_mm_s == 0 && meas_mm_s == 0)
        pid_idle(&pid, meas_mm_s);
    else
        pwm = pid_step(&pid, target_mm_s, meas_mm_s);
    motor_set(pwm);

    /* |PWM| >= 100 for 100 ticks (500 ms) without one count: a blocked wheel or a dead encoder.
     * Latched, and the motor stays off until CLEAR_FAULTS. */
    int32_t count = encoder_count();
    if (pwm < ENCODER_STALL_PWM && pwm > -ENCODER_STALL_PWM) {
        stall_ticks = 0;
    } else if (count != stall_count) {
        stall_ticks = 0;
    } else if (++stall_ticks >= ENCODER_STALL_TICKS) {
        faults |= FAULT_ENCODER_STALL;
        disable();
    }
    stall_count = count;
}

void control_battery_tick(void)
{
    battery_sample();
    if (battery_mv() < cfg.low_battery_mv)
        faults |= FAULT_LOW_BATTERY;
}

void control_set_fault(uint16_t fault)
{
    faults |= fault;
}

void control_fill_telemetry(msg_telemetry_t *t)
{
    uint16_t mv = battery_mv();
    int16_t pwm = motor_get();
    t->drive_seq = drive_seq;
    t->encoder_count = encoder_count();
    t->wheel_speed_mm_s = meas_mm_s;
    t->battery_mv = mv;
    t->soc_pct = convert_soc_pct(mv);
    t->servo_ddeg = servo_ddeg;
    t->motor_pwm = pwm;
    t->status = (uint16_t)((status & ~STATUS_MOTOR_ACTIVE) | (pwm != 0 ? STATUS_MOTOR_ACTIVE : 0));
    t->faults = faults;
}

uint16_t control_watchdog_trips(void)
{
    return watchdog_trips;
}
